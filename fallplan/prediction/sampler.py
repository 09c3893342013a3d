"""Sampled trajectory prediction: K rollouts per goal through a cached step field.

Every step obeys the room rule of :class:`fallplan.prediction.free_space.FreeSpace`: no
predicted position inside furniture, a wall or off the floor, and no step across one (a refused
step's random part is redrawn a bounded number of times, then the step slides along the boundary,
then the sample waits; samples that wait for several steps are flagged in ``Prediction.stuck``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fallplan.errors import ConfigError
from fallplan.fallrisk import STANDING, WALKING
from fallplan.prediction.field import CachedField
from fallplan.prediction.free_space import FreeSpace, gaussian_steps
from fallplan.room.spec import Room
from fallplan.trajectory import wrap_angle


@dataclass(frozen=True)
class Prediction:
    """S weighted sampled futures over H steps (index 0 is the current pose).

    positions (S, H+1, 2), times (H+1,), weights (S,) summing to 1, goal_index (S,) into
    ``goals``, headings, speeds, turn_rates and activities (S, H+1); ``stuck`` (S,) marks samples
    the room rule held in place for ``FreeSpace.stuck_steps`` consecutive steps or more (all
    False without a room).
    """

    positions: np.ndarray
    times: np.ndarray
    weights: np.ndarray
    goal_index: np.ndarray
    goals: tuple[str, ...]
    headings: np.ndarray
    speeds: np.ndarray
    turn_rates: np.ndarray
    activities: np.ndarray
    stuck: np.ndarray | None = field(default=None)

    def __post_init__(self):
        if self.stuck is None:
            object.__setattr__(self, "stuck", np.zeros(len(self.weights), dtype=bool))

    @property
    def n_samples(self) -> int:
        return len(self.weights)

    @property
    def horizon(self) -> int:
        return self.positions.shape[1] - 1


class TrajectorySampler:
    """Roll out steps Delta ~ N(mu, sigma^2) per goal from a :class:`CachedField`.

    Parameters
    ----------
    field : CachedField
    goal_positions : dict goal -> (2,) position; a sample stops within ``goal_radius`` of it
    samples_per_goal : int (K, default 20)
    horizon : int (H steps, default 20)
    dt : float (s, default 0.5)
    goal_radius : float (m, default 0.2)
    free_space : FreeSpace or Room, optional
        The room the samples obey (a Room gets a default :class:`FreeSpace`). Without it the
        samples ignore the room, which only suits tests of the motion model itself.
    """

    def __init__(
        self,
        field: CachedField,
        goal_positions: dict,
        samples_per_goal: int = 20,
        horizon: int = 20,
        dt: float = 0.5,
        goal_radius: float = 0.2,
        free_space: FreeSpace | Room | None = None,
    ):
        if samples_per_goal < 1 or horizon < 1 or not dt > 0 or not goal_radius > 0:
            raise ConfigError("sampler: samples_per_goal and horizon must be >= 1, dt and goal_radius > 0")
        self.field = field
        self.goal_xy = np.array([goal_positions[g] for g in field.goals], dtype=float)
        self.samples_per_goal = samples_per_goal
        self.horizon = horizon
        self.dt = dt
        self.goal_radius = goal_radius
        self.free_space = FreeSpace(free_space) if isinstance(free_space, Room) else free_space

    def sample(self, xy, probabilities: dict, seed=None, t0: float = 0.0, heading: float | None = None) -> Prediction:
        """Sampled futures from position ``xy`` given goal probabilities (goals of the field)."""
        xy = np.asarray(xy, dtype=float)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise ConfigError(f"sampler: the current position must be 2 finite numbers, got {xy.tolist()}")
        unknown = set(probabilities) - set(self.field.goals)
        if unknown:
            raise ConfigError(f"sampler: no motion model for goals {sorted(unknown)}")
        rng = np.random.default_rng(seed)
        goals = [g for g in self.field.goals if probabilities.get(g, 0.0) > 0]
        if not goals:
            raise ConfigError("sampler: every goal has probability 0")
        field_index = np.array([self.field.goals.index(g) for g in goals])
        K, H = self.samples_per_goal, self.horizon
        goal_of_sample = np.repeat(field_index, K)
        total = sum(probabilities[g] for g in goals)
        weights = np.repeat([probabilities[g] / total / K for g in goals], K)
        S = len(goal_of_sample)
        positions = np.empty((S, H + 1, 2))
        positions[:, 0] = xy
        arrived = np.zeros((S, H + 1), dtype=bool)
        target = self.goal_xy[goal_of_sample]
        arrived[:, 0] = np.linalg.norm(xy - target, axis=1) < self.goal_radius
        waiting = np.zeros(S, dtype=int)
        stuck = np.zeros(S, dtype=bool)
        free = self.free_space
        if free is not None:
            bound = np.repeat(free.start_bound(xy[None]), S)
            required = free.required_clearance(bound)
        for h in range(H):
            mean, variance = self.field.lookup(goal_of_sample, positions[:, h])
            std = np.sqrt(variance)
            moving = ~arrived[:, h]
            if free is None:
                step = mean + std * rng.standard_normal((S, 2))
                step[~moving] = 0.0
            else:
                propose = gaussian_steps(mean, std, rng)
                step, refused, bound = free.advance(positions[:, h], bound, required, propose, moving)
                waiting = np.where(refused, waiting + 1, 0)
                stuck |= waiting >= free.stuck_steps
            positions[:, h + 1] = positions[:, h] + step
            arrived[:, h + 1] = arrived[:, h] | (
                np.linalg.norm(positions[:, h + 1] - target, axis=1) < self.goal_radius
            )
        headings, speeds, turn_rates = step_kinematics(positions, self.dt, heading)
        activities = np.where(arrived, STANDING, WALKING).astype(np.int8)
        goal_names = tuple(self.field.goals)
        return Prediction(
            positions,
            t0 + self.dt * np.arange(H + 1),
            weights,
            goal_of_sample,
            goal_names,
            headings,
            speeds,
            turn_rates,
            activities,
            stuck,
        )


def step_kinematics(positions: np.ndarray, dt: float, heading: float | None):
    """Heading, speed and turn rate of each sample point from the step that led to it."""
    steps = np.diff(positions, axis=1)
    length = np.linalg.norm(steps, axis=2)
    direction = np.arctan2(steps[..., 1], steps[..., 0])
    S, H = length.shape
    headings = np.empty((S, H + 1))
    headings[:, 0] = direction[:, 0] if heading is None else heading
    for h in range(H):
        headings[:, h + 1] = np.where(length[:, h] > 1e-3, direction[:, h], headings[:, h])
    speeds = np.concatenate([length[:, :1], length], axis=1) / dt
    turn_rates = np.concatenate([np.zeros((S, 1)), wrap_angle(np.diff(headings, axis=1)) / dt], axis=1)
    return headings, speeds, turn_rates
