"""Walking styles: how a patient's timing along a solved path differs from the optimiser's.

The trajectory optimisation gives each patient one smooth speed profile (accelerate, cruise,
slow down). A style re-times the solved path without moving it: the patient's progress along the
path runs at a rate m(t) in [0, 1] of the planned one,

    m(t) = (1 - v (1 - cos(2 pi t / T + phi)) / 2) * prod_pauses (1 - w_p(t)),

a periodic slow-down of depth v and period T (random phase phi), and now and then a pause: a
window w_p that ramps from 0 to 1 with a raised cosine, holds for the pause's duration and ramps
back. The new waypoints are the planned waypoints interpolated linearly at the warped times, so
they lie on the planned (clearance-checked) polyline and are never faster than the plan. The ramps
are sized from the patient's speed limit so that the deceleration a pause adds stays within half
the acceleration limit.

The warp's acceleration adds to the plan's (x'' = m^2 p'' + m' p'), so where the plan itself
accelerates or brakes at its limit a full-depth warp can exceed it; a bend cut by a chord can
also come closer to furniture than the plan. The generator therefore checks a restyled walk
again (limits and clearance) like any other walk, and where its draws fail, it weakens the last:
the rate 1 - s (1 - m(t)) at strength s = 1/2, 1/4, 1/8, taking the strongest that passes
(:func:`retime`'s ``strength``); a walk that none passes is reported as infeasible. Most
failures are of clearance: a re-timing moves the samples off the plan's vertices, and their chords
cut the corners the plan takes at its exact clearance by a centimetre or two; so each draw is
also tried with the sample nearest to each vertex moved onto it (``on_vertices``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fallplan.patient.config import WalkingStyle

#: Resolution of the time warp, in fractions of a step.
_SUBSTEPS = 20


def rate_profile(
    times: np.ndarray,
    style: WalkingStyle,
    phase: float,
    pause_starts: np.ndarray,
    ramp: float,
) -> np.ndarray:
    """The progress rate m(t) at ``times`` (s) for one patient's draws."""
    times = np.asarray(times, dtype=float)
    rate = 1.0 - style.speed_variation * 0.5 * (1.0 - np.cos(2 * np.pi * times / style.speed_period + phase))
    for start in np.asarray(pause_starts, dtype=float):
        rate = rate * (1.0 - _window(times - start, ramp, style.pause_duration))
    return rate


def _window(t: np.ndarray, ramp: float, hold: float) -> np.ndarray:
    """0 before 0, a raised-cosine ramp to 1 over ``ramp`` s, 1 for ``hold`` s, the ramp back down."""
    rise = np.clip(t / ramp, 0.0, 1.0)
    fall = np.clip((t - ramp - hold) / ramp, 0.0, 1.0)
    return 0.5 * (1 - np.cos(np.pi * rise)) - 0.5 * (1 - np.cos(np.pi * fall))


@dataclass(frozen=True)
class StyleDraw:
    """One patient's draws of a style: the phase of the slow-down, the pauses' start times (s) and
    the length (s) of their ramps."""

    phase: float
    pause_starts: np.ndarray
    ramp: float


def draw_style(
    planned_duration: float, dt: float, style: WalkingStyle, max_speed: float, max_acceleration: float, rng
) -> StyleDraw:
    """Draws, in this order: the phase of the slow-down, the number of pauses (Poisson with mean
    ``pause_rate`` x the planned walking time) and their start times (uniform over the walk)."""
    phase = float(rng.uniform(0, 2 * np.pi))
    count = int(rng.poisson(style.pause_rate * planned_duration))
    # A raised-cosine ramp of length r adds at most v * pi / (2 r) of deceleration at speed v.
    ramp = max(dt, np.pi * max_speed / max_acceleration)
    pause_starts = np.sort(rng.uniform(0.0, max(planned_duration - ramp, 0.0), size=count))
    return StyleDraw(phase, pause_starts, ramp)


def retime(
    waypoints: np.ndarray,
    dt: float,
    style: WalkingStyle,
    draw: StyleDraw,
    strength: float = 1.0,
    on_vertices: bool = False,
) -> np.ndarray:
    """The walking ``waypoints`` (planned at step ``dt``) re-timed by one draw of ``style``.

    The progress rate is 1 - ``strength`` (1 - m(t)); strength 0 gives the waypoints back. With
    ``on_vertices``, the re-timed sample nearest to each planned waypoint (in planned time) is
    moved onto it, so that the walk turns the plan's corners where the plan does instead of
    cutting them with a chord.
    """
    waypoints = np.asarray(waypoints, dtype=float)
    planned_duration = dt * (len(waypoints) - 1)
    fine_dt = dt / _SUBSTEPS
    slowest = 1.0 - strength * style.speed_variation
    pauses = len(draw.pause_starts)
    longest = (planned_duration / max(slowest, 0.05)) + pauses * (style.pause_duration + 2 * draw.ramp) + 2 * dt
    fine_times = np.arange(0.0, longest + fine_dt, fine_dt)
    rate = 1.0 - strength * (1.0 - rate_profile(fine_times, style, draw.phase, draw.pause_starts, draw.ramp))
    progress = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * fine_dt)])
    planned_time = np.minimum(progress[::_SUBSTEPS], planned_duration)
    arrived = np.flatnonzero(planned_time >= planned_duration - 1e-9)
    last = int(arrived[0]) if len(arrived) else len(planned_time) - 1
    planned_time = planned_time[: last + 1]
    planned_time[-1] = planned_duration
    knots = dt * np.arange(len(waypoints))
    if on_vertices and len(planned_time) > 2:
        nearest = np.abs(planned_time[None, 1:-1] - knots[1:-1, None]).argmin(axis=1) + 1
        planned_time[nearest] = knots[1:-1]
    restyled = np.column_stack([np.interp(planned_time, knots, waypoints[:, k]) for k in range(2)])
    restyled[0], restyled[-1] = waypoints[0], waypoints[-1]
    return restyled


def restyle(
    waypoints: np.ndarray,
    dt: float,
    style: WalkingStyle,
    max_speed: float,
    max_acceleration: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """The walking ``waypoints`` (planned at step ``dt``) re-timed in ``style``; same path, same ends.

    One :func:`draw_style` from ``rng``, then :func:`retime` at full strength.
    """
    waypoints = np.asarray(waypoints, dtype=float)
    if not style.active:
        return waypoints
    draw = draw_style(dt * (len(waypoints) - 1), dt, style, max_speed, max_acceleration, rng)
    return retime(waypoints, dt, style, draw)
