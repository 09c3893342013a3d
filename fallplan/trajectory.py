"""A patient trajectory as arrays (no object per point), shared by every layer.

``t (T,)`` seconds, ``xy (T, 2)`` metres, ``heading (T,)`` radians, ``speed (T,)`` m/s,
``turn_rate (T,)`` rad/s and ``activity (T,)`` integer codes (see :mod:`fallplan.fallrisk`),
plus the start and goal place names and whether the patient holds the walker.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


def wrap_angle(angle):
    """Wrap angles to (-pi, pi]."""
    shifted = -np.asarray(angle) + np.pi
    if shifted.size <= 64:
        return -(shifted % (2 * np.pi) - np.pi)
    # The remainder returns a value in [0, 2 pi) as it is (and -0 as +0, which the rest maps
    # alike): only the others need it, and it is slow.
    outside = shifted < 0
    outside |= shifted >= 2 * np.pi
    outside |= np.isnan(shifted)
    if outside.any():
        shifted[outside] %= 2 * np.pi
    shifted -= np.pi
    return np.negative(shifted, out=shifted)


def rising_samples(sit_to_stand_duration: float, dt: float) -> int:
    """Samples of a sit-to-stand at a sitting start (its first sample is the timeline's first)."""
    return 1 + int(round(sit_to_stand_duration / dt))


def sitting_samples(stand_to_sit_duration: float, dt: float) -> int:
    """Samples of a stand-to-sit at a sitting goal."""
    return int(round(stand_to_sit_duration / dt))


def turn_samples(delta, rate: float, dt: float):
    """Samples of a turn on the spot through angle(s) ``delta`` at ``rate`` rad/s (the start excluded)."""
    return np.ceil(np.abs(wrap_angle(delta)) / (rate * dt) - 1e-9).astype(int)


def densify(xy: np.ndarray, per_segment: int = 10) -> np.ndarray:
    """Points (P, 2) along a polyline: each segment split into ``per_segment`` pieces, ends kept."""
    xy = np.asarray(xy, dtype=float)
    fraction = np.arange(per_segment) / per_segment
    steps = np.diff(xy, axis=0)
    inner = (xy[:-1, None, :] + fraction[None, :, None] * steps[:, None, :]).reshape(-1, 2)
    return np.vstack([inner, xy[-1:]])


@dataclass(frozen=True)
class Trajectory:
    """A sampled patient trajectory."""

    t: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    turn_rate: np.ndarray
    activity: np.ndarray
    start: str = ""
    goal: str = ""
    aided: bool = False
    metadata: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        n = len(self.t)
        for name in ("xy", "heading", "speed", "turn_rate", "activity"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"trajectory field {name} has {len(getattr(self, name))} samples, t has {n}")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def path_length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1)))

    def resample(self, dt: float) -> Trajectory:
        """Linear resampling of positions and headings at step ``dt``; activities hold."""
        times = np.arange(self.t[0], self.t[-1] + 1e-9, dt)
        xy = np.column_stack([np.interp(times, self.t, self.xy[:, k]) for k in range(2)])
        unwrapped = np.unwrap(self.heading)
        heading = wrap_angle(np.interp(times, self.t, unwrapped))
        index = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, len(self.t) - 1)
        return replace(
            self,
            t=times,
            xy=xy,
            heading=heading,
            speed=np.interp(times, self.t, self.speed),
            turn_rate=self.turn_rate[index],
            activity=self.activity[index],
        )

    def slice(self, start: int, stop: int | None = None) -> Trajectory:
        """Samples ``start:stop`` as a new trajectory."""
        part = np.s_[start:stop]
        return replace(
            self,
            t=self.t[part],
            xy=self.xy[part],
            heading=self.heading[part],
            speed=self.speed[part],
            turn_rate=self.turn_rate[part],
            activity=self.activity[part],
        )
