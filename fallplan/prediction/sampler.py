"""Sampled trajectory prediction: K rollouts per goal through a cached step field.

Steps.  Step k of a sample toward goal g is mu_g(x_k) + sigma_g(x_k) * e_k per axis, where the
standardised deviation follows an AR(1) process e_k = rho e_{k-1} + sqrt(1 - rho^2) eps_k. Each
step's marginal is the GP's (rho = 0 gives independent steps); with rho > 0 a patient who walks
faster or more to the left than the mean keeps doing so for a while, as real walks do, so that
headings and turn rates come from motion that is smooth at the scale of a step rather than
from independent per-step noise. rho is the motion model's ``step_correlation_`` (learned on
held-out walks, see :class:`fallplan.prediction.MotionModel`), carried by the field; where the
model learned it by the distance from the goal (``step_correlations_``), rho_k is taken at the
sample's distance from its goal before step k, so that a deviation decays as the goal nears, as a
patient steers it out (a persistent sideways deviation would otherwise carry a sample past the
small arrival radius, to circle in late). ``step_correlation`` overrides it with one rho. Given the
previous observed position, e_0 is the observed step's standardised deviation (clipped to
+-3); otherwise it is drawn from the stationary N(0, 1).

Room.  Every step obeys the room rule of :class:`fallplan.prediction.free_space.FreeSpace`: no
predicted position inside furniture, a wall or off the floor, and no step across one (a refused
step is redrawn a bounded number of times, its deviation from the stationary N(0, 1), then it
slides along the boundary, then the sample waits; samples that wait for several steps are
flagged in ``Prediction.stuck``).

Goals.  A sample stops where it first comes within ``finish_radius`` of its goal and stands. With
an activity timeline that is the generator's :func:`fallplan.patient.activities.arrival_radius`
(its goal jitter ``goal_jitter`` plus its arrival step ``MIN_STEP_M``: a generated walk ends
where it first comes that close to its goal); without one, ``goal_radius``.

Activities.  With an :class:`ActivityTimeline`, a sample that starts at its start place
(``AtStart``) first rises (sitting starts: sit-to-stand for the generator's duration) and turns on
the spot towards its first step, and a sample that reaches a sitting goal turns on the spot to the
goal's heading and sits down, with the generator's durations and turning rate
(:mod:`fallplan.patient.activities` uses the same counts, :func:`fallplan.trajectory.rising_samples`
and its siblings). With the timeline and a field that carries a pause model (the training walks'
pauses, :class:`fallplan.prediction.pauses.PauseModel`), a sample also pauses on its way where
the walks toward its goal do: the walk is rolled out without pauses, then the pause is put into
the timeline in one vectorised pass (``_pauses``): at the first cell it enters where a draw falls
under the probability that a training walk passing there paused, it stands for a number of points
drawn from the goal's pauses, turning on the spot towards its next step at the generator's rate,
and walks on from there, the rest of the walk that much later (at most one pause per sample).

Turning.  With the timeline, a sample turns as the generator lets its walks turn: by its turn-rate
constraint, two consecutive steps longer than ``MIN_STEP_M`` differ in direction by at most the
generator's ``max_turn_rate`` times dt (0.6 rad), and a sharper turn needs a stop. A drawn step that
turns more sharply from the sample's step before (the observed one before the first; none at the
start, where the sample turns on the spot anyway) is replaced by the nearest step the limit allows,
its projection onto the direction turned the limit from the step before: a turn a little too sharp
is walked round at the limit with a shorter step, as the walks round a corner (walks of seed 1 from
Main Door to the Toilet turn 0.4-0.6 rad at 95 % of their steps through their U-turn, never more,
while 46 % of the unlimited samples' steps there turned more than 0.6 rad, and 23-35 % from every
start); a step that turns back (about 112 degrees or more for a 0.25 m step) shrinks to a stop, no
longer than ``MIN_STEP_M``, and the sample stands there for as long as the turn its draw asked for
takes on the spot at the generator's ``turn_in_place_rate`` (:func:`fallplan.trajectory.turn_samples`,
as at the start and the goal), the rest of the walk that much later; its next step may face
anywhere, as after a walk's stop. The deviation that persists into the next step is the draw's (the
patient's own pace and drift), not the limit's bend of it. The limit applies to each draw before the
room rule, which has the last word (a refused step's redraws and its slide along a boundary may turn
further); it is not a tuned factor: both numbers are the generator's configuration.

Headings and walking.  With the timeline, a sample's points walk, stand and turn by the
generator's rules (:mod:`fallplan.patient.activities`, one source), applied to the sample's own
steps: a point walks unless its steps before and after are both shorter than ``MIN_STEP_M``
(:func:`~fallplan.patient.activities.walking_points`); it faces its next step and keeps its heading
where that step is no longer than ``MIN_STEP_M`` (:func:`~fallplan.patient.activities.step_headings`);
and a run of standing points between two walking ones turns on the spot towards the next walking
heading at the generator's ``turn_in_place_rate``
(:func:`~fallplan.patient.activities.turn_while_standing`). The direction a step faces is that of
the sampled path smoothed at the scale of a step: each step averaged with its neighbours, 1/4,
1/2, 1/4 (``_path_headings``), so that the noise of a single step, which no patient steers, does
not turn the body, while turns over two steps and more stay; whether a step turns the body at all
is its own length, so that a point where the sample stops, arrives or creeps keeps its heading as
a walk's does. Smoothing a path that turns at the limit with steps of different lengths can turn
a heading faster than the limit: between two steps longer than ``MIN_STEP_M`` the heading turns at
most ``max_turn_rate`` times dt, the rest of a sharper turn over the next points, so that no walking
point turns faster than the walks do between two steps (only the first after a stop may, as in the
walks). Standing points turn on the spot at the generator's ``turn_in_place_rate`` (the start, a
pause, a stop of the turn limit, a sitting goal).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fallplan.errors import ConfigError
from fallplan.fallrisk import SIT_TO_STAND, STAND_TO_SIT, STANDING, WALKING
from fallplan.patient.activities import MIN_STEP_M, arrival_radius, step_headings, turn_while_standing, walking_points
from fallplan.prediction.field import CachedField
from fallplan.prediction.free_space import FreeSpace, _as_pairs, _as_rows, _row_norm, gaussian_steps, redrawn_steps
from fallplan.room.spec import Room
from fallplan.trajectory import rising_samples, sitting_samples, turn_samples, wrap_angle

#: An observed step's standardised deviation is clipped to this (a goal the step contradicts
#: would otherwise start its samples walking away from it).
_MAX_DEVIATION = 3.0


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


@dataclass(frozen=True)
class ActivityTimeline:
    """The activities around a walk, as the patient generator makes them.

    Build it with :meth:`from_generator` from the generator's configuration (the
    ``GeneratorConfig`` of the data, or its dict from a dataset's manifest) so that both
    timelines have one source.
    """

    sit_to_stand_duration: float
    stand_to_sit_duration: float
    turn_in_place_rate: float
    goal_headings: dict  # goal -> heading at the goal (rad)
    sitting_goals: frozenset
    max_turn_rate: float = np.inf  # rad/s while walking (the generator's; inf: no limit)

    @staticmethod
    def from_generator(config, room: Room) -> ActivityTimeline:
        """From a ``GeneratorConfig`` (or its ``to_dict()``) and the room's places."""
        values = config if isinstance(config, dict) else config.to_dict()
        try:
            durations = [float(values[k]) for k in ("sit_to_stand_duration", "stand_to_sit_duration")]
            rate, max_turn_rate = (float(values[k]) for k in ("turn_in_place_rate", "max_turn_rate"))
        except (KeyError, TypeError, ValueError) as error:
            raise ConfigError(f"activity timeline: the generator configuration lacks {error}") from None
        goals = [p for p in room.places if p.goal is not None]
        return ActivityTimeline(
            *durations,
            rate,
            {p.name: float(p.goal.pose.heading) for p in goals},
            frozenset(p.name for p in goals if p.is_sitting_goal),
            max_turn_rate,
        )


@dataclass(frozen=True)
class AtStart:
    """The patient is still at the start place, ``elapsed`` seconds into the trajectory's timeline.

    ``heading`` is the start pose's; ``sitting`` whether the start is a sitting one. Time beyond
    the sit-to-stand (or the standing first sample) counts as turning on the spot: the samples
    continue the turn towards their first step rather than begin it again.
    """

    heading: float
    sitting: bool
    elapsed: float = 0.0


class TrajectorySampler:
    """Roll out steps per goal from a :class:`CachedField` (see the module docstring).

    Parameters
    ----------
    field : CachedField
    goal_positions : dict goal -> (2,) position; a sample stops near it (``finish_radius``)
    samples_per_goal : int (K, default 20)
    horizon : int (H steps, default 20)
    dt : float (s, default 0.5)
    goal_radius : float (m, default 0.2)
    free_space : FreeSpace or Room, optional
        The room the samples obey (a Room gets a default :class:`FreeSpace`). Without it the
        samples ignore the room, which only suits tests of the motion model itself.
    activities : ActivityTimeline, optional
        Rising, turning and sitting around the walk, samples that stop where the walks do, headings
        facing the next step, steps and headings within the generator's turn limit (the generator's
        timeline). Without it a sample stops within
        ``goal_radius`` of its goal, every point walks or stands, and headings, speeds and turn
        rates come from the step that led to a point.
    step_correlation : float, optional
        rho of the step deviations, the same everywhere (0: independent steps). Default: the
        field's, the motion model's learned persistence by the distance from the goal
        (``field.step_correlations`` at ``field.correlation_distances``, linear between them), or
        its one ``field.step_correlation`` (0 for a field without one).
    goal_jitter : float
        The generator's ``jitter`` of its goal positions (m); with ``activities``, a sample stops
        within ``goal_jitter + MIN_STEP_M`` of its goal, where the generated walks end.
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
        activities: ActivityTimeline | None = None,
        step_correlation: float | None = None,
        goal_jitter: float = 0.0,
    ):
        if samples_per_goal < 1 or horizon < 1 or not dt > 0 or not goal_radius > 0:
            raise ConfigError("sampler: samples_per_goal and horizon must be >= 1, dt and goal_radius > 0")
        if step_correlation is None:
            distances = np.asarray(getattr(field, "correlation_distances", np.zeros(1)), dtype=float)
            rhos = np.asarray(getattr(field, "step_correlations", [getattr(field, "step_correlation", 0.0)]), float)
        else:
            distances, rhos = np.zeros(1), np.array([float(step_correlation)])
        if not np.all((rhos >= 0) & (rhos < 1)):
            raise ConfigError(f"sampler: step_correlation must be in [0, 1), got {rhos.tolist()}")
        rho = float(rhos[0])
        self.field = field
        self.goal_xy = np.array([goal_positions[g] for g in field.goals], dtype=float)
        self.samples_per_goal = samples_per_goal
        self.horizon = horizon
        self.dt = dt
        self.goal_radius = goal_radius
        self.free_space = FreeSpace(free_space) if isinstance(free_space, Room) else free_space
        self.activities = activities
        limit = np.inf if activities is None else activities.max_turn_rate * dt
        # the generator's turn limit on the samples' steps and headings (None: no limit)
        self._turn_limit = None if limit >= np.pi else _TurnLimit(limit, activities.turn_in_place_rate, dt)
        self.step_correlation = rho
        # rho by the distance from the goal (None: ``step_correlation`` everywhere)
        self._correlation_table = (distances, rhos) if len(rhos) > 1 and np.ptp(rhos) > 0 else None
        if not goal_jitter >= 0:
            raise ConfigError(f"sampler: goal_jitter must be >= 0, got {goal_jitter!r}")
        self.goal_jitter = float(goal_jitter)

    def sample(
        self,
        xy,
        probabilities: dict,
        seed=None,
        t0: float = 0.0,
        heading: float | None = None,
        previous_xy=None,
        at_start: AtStart | None = None,
    ) -> Prediction:
        """Sampled futures from position ``xy`` given goal probabilities (goals of the field).

        ``heading`` is the patient's current heading (kept while a sample stands still);
        ``previous_xy`` the previous observed position (conditions the first step deviation);
        ``at_start`` says the patient has not left the start place yet (see :class:`AtStart`).
        """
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
        # At the start the patient has not stepped yet: the first deviation is not conditioned.
        walk, arrived, stuck = self._walk(xy, goal_of_sample, None if at_start else previous_xy, rng)
        if heading is None and previous_xy is not None:
            step = xy - np.asarray(previous_xy, float)
            heading = float(np.arctan2(step[1], step[0])) if np.linalg.norm(step) > 1e-3 else None
        goal_names = tuple(self.field.goals)
        if self.activities is None:
            positions, activities = walk, np.where(arrived, STANDING, WALKING)
            headings, speeds, turn_rates = step_kinematics(walk, self.dt, heading)
        else:
            observed = None if at_start or previous_xy is None else xy - np.asarray(previous_xy, float)
            positions, headings, activities = self._timeline(
                walk, arrived, goal_of_sample, goal_names, heading, at_start, observed, rng
            )
            steps = _row_norm(np.diff(positions, axis=1))
            speeds = np.concatenate([steps, np.zeros((len(weights), 1))], axis=1) / self.dt
            turn_rates = np.concatenate(
                [np.zeros((len(weights), 1)), wrap_angle(np.diff(headings, axis=1)) / self.dt], axis=1
            )
        return Prediction(
            positions,
            t0 + self.dt * np.arange(H + 1),
            weights,
            goal_of_sample,
            goal_names,
            wrap_angle(headings),
            speeds,
            turn_rates,
            activities.astype(np.int8),
            stuck,
        )

    # -- the walk -------------------------------------------------------------------------------

    def _walk(self, xy, goal_of_sample, previous_xy, rng):
        """Walking rollouts (S, H+1, 2), whether each point has arrived, and the stuck flags."""
        S, H = len(goal_of_sample), self.horizon
        rho = self.step_correlation
        innovation = np.sqrt(1.0 - rho**2)
        by_distance = self._correlation_table
        correlated = bool(rho) or by_distance is not None
        # Step-major while walking: each step's positions and flags are contiguous.
        path = np.empty((H + 1, S, 2))
        path[0] = xy
        arrived = np.zeros((H + 1, S), dtype=bool)
        target = self.goal_xy[goal_of_sample]
        finish = self.finish_radius
        distance = _row_norm(xy - target)
        arrived[0] = distance < finish
        deviation = self._initial_deviation(xy, previous_xy, goal_of_sample, rng)
        free = self.free_space
        if free is not None:
            refusals = np.zeros((H, S), dtype=bool)
            bound = np.repeat(free.start_bound(xy[None]), S)
            required = free.required_clearance(bound[0])  # the same for all: they start at xy
        corners = self.field.corner_rows(goal_of_sample)
        limit = self._turn_limit
        if limit is not None:  # the step before the first: the observed one (none at the start)
            previous = np.zeros((S, 2)) if previous_xy is None else np.tile(xy - np.asarray(previous_xy, float), (S, 1))
            standing = np.zeros(S, dtype=int)  # further steps a sample stands, turning on the spot
        for h in range(H):
            here = path[h]
            mean, variance = self.field.interpolate(corners, here)
            std = np.sqrt(variance, out=variance)
            moving = ~arrived[h]
            if limit is not None:
                limited = limit.after(previous)
                if standing.any():
                    moving &= standing == 0
                    np.subtract(standing, 1, out=standing, where=standing > 0)
            if by_distance is not None:  # the deviation decays as the goal nears
                rho = np.interp(distance, *by_distance)[:, None]
                innovation = np.sqrt(1.0 - rho * rho)
            persistent = rho * deviation if correlated else 0.0
            if free is None:
                deviation = persistent + innovation * rng.standard_normal((S, 2))
                step = np.where(moving[:, None], mean + std * deviation, 0.0)
                if limit is not None:
                    step = limited.limit_steps(step)
            else:
                propose = (
                    _correlated_steps(mean, std, persistent, innovation, rng)
                    if correlated
                    else gaussian_steps(mean, std, rng)
                )
                if limit is not None:
                    propose = limited.proposing(propose)
                step, refused, bound = free.advance(here, bound, required, propose, moving)
                refusals[h] = refused
                if correlated:  # the deviations carry over only with a correlation
                    deviation = (step - mean) / std
                    np.copyto(deviation, 0.0, where=(refused | ~moving)[:, None])
            if limit is not None:
                previous = step
                taken = limited.taken(step)
                if taken is not None:
                    rows, drawn, turns, stopped = taken
                    if correlated and free is not None:  # the patient's own pace and drift persist, not the bend
                        own = ~refused[rows]
                        kept = rows[own]
                        deviation[kept] = (drawn[own] - mean[kept]) / std[kept]
                    if stopped.any():
                        standing[rows[stopped]] = limit.turn_on_the_spot(turns[stopped])
            there = np.add(here, step, out=path[h + 1])
            distance = _row_norm(there - target)
            np.logical_or(arrived[h], distance < finish, out=arrived[h + 1])
        stuck = np.zeros(S, dtype=bool) if free is None else _held_for(refusals, free.stuck_steps)
        walk = np.ascontiguousarray(path.transpose(1, 0, 2))
        return walk, np.ascontiguousarray(arrived.T), stuck

    @property
    def finish_radius(self) -> float:
        """Distance (m) from its goal at which a sample has arrived (see the module docstring),
        capped at ``goal_radius``."""
        if self.activities is None:
            return self.goal_radius
        return min(arrival_radius(self.goal_jitter), self.goal_radius)

    def _initial_deviation(self, xy, previous_xy, goal_of_sample, rng) -> np.ndarray:
        """e_0 per sample: the observed step's standardised deviation per goal, or N(0, 1) draws."""
        S = len(goal_of_sample)
        if self.step_correlation == 0 and self._correlation_table is None:
            return np.zeros((S, 2))  # unused, and no draw
        if previous_xy is None:
            return rng.standard_normal((S, 2))
        previous = np.repeat(np.asarray(previous_xy, float).reshape(1, 2), S, axis=0)
        mean, variance = self.field.lookup(goal_of_sample, previous)
        return np.clip((xy - previous - mean) / np.sqrt(variance), -_MAX_DEVIATION, _MAX_DEVIATION)

    # -- the activities around it -------------------------------------------------------------------

    def _timeline(self, walk, arrived, goal_of_sample, goal_names, heading, at_start, observed, rng=None):
        """Positions, headings and activities (S, H+1) of the walks with their activities (``observed``:
        the patient's last observed step (2,), None at the start or without one)."""
        S, H1 = arrived.shape
        plan = self.activities
        walks = walking_points(walk)  # (S, H+1), the generator's rule on the sample's steps
        walk_headings = turn_while_standing(
            _path_headings(walk, observed, heading, self._turn_limit), walks, plan.turn_in_place_rate, self.dt
        )
        arrival = np.where(arrived.any(axis=1), np.argmax(arrived, axis=1), H1)  # walk index of arrival
        j = np.arange(H1)[None, :]
        if plan is None or at_start is None:
            lead, offset = np.zeros(S, dtype=int), np.zeros(S, dtype=int)
            start_heading = walk_headings[:, 0]
        else:
            rising = rising_samples(plan.sit_to_stand_duration, self.dt) if at_start.sitting else 1
            elapsed = int(round(at_start.elapsed / self.dt))
            lead = np.full(S, max(rising - elapsed, 0))
            # Time at the start beyond the rise went into the turn: it continues from where it is.
            start_heading = np.full(S, at_start.heading)
            full_delta = wrap_angle(walk_headings[:, 0] - start_heading)
            full_turn = turn_samples(full_delta, plan.turn_in_place_rate, self.dt)
            done = np.minimum(max(elapsed - rising, 0), full_turn)
            start_heading = start_heading + full_delta * done / np.maximum(full_turn, 1)
            turn = full_turn - done
            offset = lead + turn - 1  # the walk's index 1 comes right after the turn
            offset = np.where(lead + turn == 0, 0, offset)
        pause_at, pause_length = self._pauses(walk, arrival, goal_of_sample, rng)
        shifted = j - offset[:, None]  # the walk's index, before the pause
        after_pause = shifted > pause_at[:, None]
        pausing = after_pause & (shifted <= (pause_at + pause_length)[:, None])
        w = np.clip(
            np.where(after_pause, np.maximum(shifted - pause_length[:, None], pause_at[:, None]), shifted), 0, H1 - 1
        )
        # Each sample's points of its walk at w, as flat gathers (faster than indexing by rows and w).
        flat = w + np.arange(0, S * H1, H1)[:, None]
        positions = _as_rows(_as_pairs(walk.reshape(-1, 2))[flat.ravel()]).reshape(S, H1, 2)
        headings = walk_headings.ravel()[flat]
        # Walking up to and including the arrival point where the sample steps (the current point
        # walks unless it has arrived).
        stepping = walks.ravel()[flat] | (j == 0)
        walking = ((w < arrival[:, None]) | ((w == arrival[:, None]) & (j > 0))) & stepping
        activities = np.where(walking, WALKING, STANDING)
        if plan is not None and pause_length.any():
            headings = self._turn_in_pause(headings, walk_headings, shifted, pause_at, pausing)
            activities = np.where(pausing, STANDING, activities)
        if plan is not None and at_start is not None:
            in_lead = j < lead[:, None]
            in_turn = ~in_lead & (j <= offset[:, None]) & (offset[:, None] > 0)
            activities = np.where(in_lead, SIT_TO_STAND if at_start.sitting else STANDING, activities)
            activities = np.where(in_turn, STANDING, activities)
            headings = np.where(in_lead, start_heading[:, None], headings)
            turn_total = np.maximum(offset - lead + 1, 1)
            fraction = np.clip((j - lead[:, None] + 1) / turn_total[:, None], 0, 1)
            delta = wrap_angle(walk_headings[:, :1] - start_heading[:, None])
            headings = np.where(in_turn, start_heading[:, None] + delta * fraction, headings)
        if plan is not None:
            headings, activities = self._sit_down(
                headings, activities, w, arrival, goal_of_sample, goal_names, j, offset + pause_length
            )
        return positions, headings, activities

    def _pauses(self, walk, arrival, goal_of_sample, rng):
        """Where each sample pauses (S,; the walk index of its last point before the pause, H+1 for
        none) and for how many standing points (S,; 0 for none).

        A sample pauses at most once, when it first enters a cell of the field's
        :class:`fallplan.prediction.pauses.PauseModel` (a walking point before its arrival) and a
        draw falls under the cell's probability that a pass of the training walks paused there;
        the length is drawn from the goal's pauses. Without a pause model, or one whose walks
        never paused, no sample pauses and nothing is drawn.
        """
        S, H1 = walk.shape[:2]
        pauses = getattr(self.field, "pauses", None)
        if pauses is None or rng is None or self.activities is None or not pauses.pauses_anywhere:
            return np.full(S, H1), np.zeros(S, dtype=int)
        cells = pauses.cell_index(walk.reshape(-1, 2)).reshape(S, H1)
        entering = np.zeros((S, H1), dtype=bool)
        np.not_equal(cells[:, 1:], cells[:, :-1], out=entering[:, 1:])
        entering &= np.arange(H1)[None, :] < arrival[:, None]
        probability = pauses.pause_probability(np.repeat(goal_of_sample, H1), cells.ravel()).reshape(S, H1)
        pause = entering & (rng.random((S, H1)) < probability)
        pauses_at_all = pause.any(axis=1)
        pause_at = np.where(pauses_at_all, np.argmax(pause, axis=1), H1)
        length = np.where(pauses_at_all, pauses.draw_standing_points(goal_of_sample, rng), 0)
        return pause_at, length

    def _turn_in_pause(self, headings, walk_headings, shifted, pause_at, pausing):
        """Headings where a sample pauses: the point before the pause keeps the heading it came with,
        and the standing points turn on the spot from it towards the step after the pause at the
        generator's rate (what the pause is too short for is left to that step), as
        :func:`fallplan.patient.activities.turn_while_standing` turns a walk's pause."""
        S, H1 = walk_headings.shape
        rows = np.arange(S)
        at = np.minimum(pause_at, H1 - 1)
        incoming = walk_headings[rows, np.maximum(at - 1, 0)]
        delta = wrap_angle(walk_headings[rows, at] - incoming)
        step = self.activities.turn_in_place_rate * self.dt
        turned = np.minimum(step * (shifted - pause_at[:, None]), np.abs(delta)[:, None])
        turning = incoming[:, None] + np.sign(delta)[:, None] * turned
        headings = np.where(pausing, turning, headings)
        return np.where((shifted == pause_at[:, None]) & (pause_at[:, None] < H1), incoming[:, None], headings)

    def _goal_tables(self, goal_names) -> tuple[np.ndarray, np.ndarray]:
        """Per goal of ``goal_names``: whether it is a sitting goal, and its heading (0 without one), built once."""
        plan, cached = self.activities, self.__dict__.get("_goal_table")
        if cached is None or cached[0] is not plan or cached[1] != goal_names:
            sitting = np.array([g in plan.sitting_goals for g in goal_names], dtype=bool)
            heading = np.array([plan.goal_headings.get(g, 0.0) for g in goal_names], dtype=float)
            cached = self._goal_table = (plan, goal_names, sitting, heading)
        return cached[2], cached[3]

    def _sit_down(self, headings, activities, w, arrival, goal_of_sample, goal_names, j, offset):
        """After arriving at a sitting goal: turn to the goal's heading, then stand-to-sit (``offset``
        (S,): the timeline's index of the walk's index 0 at the arrival, the start and a pause counted)."""
        plan = self.activities
        sitting_goal, heading_of_goal = self._goal_tables(goal_names)
        sitting, goal_heading = sitting_goal[goal_of_sample], heading_of_goal[goal_of_sample]
        rows = np.arange(len(goal_of_sample))
        arrival_heading = headings[rows, np.clip(arrival + offset, 0, headings.shape[1] - 1)]
        delta = wrap_angle(goal_heading - arrival_heading)
        turn = turn_samples(delta, plan.turn_in_place_rate, self.dt)
        sit = sitting_samples(plan.stand_to_sit_duration, self.dt)
        after = np.where(w >= arrival[:, None], j - offset[:, None] - arrival[:, None], -1)
        turning = sitting[:, None] & (after >= 1) & (after <= turn[:, None])
        sitting_down = sitting[:, None] & (after > turn[:, None]) & (after <= turn[:, None] + sit)
        seated = sitting[:, None] & (after > turn[:, None])
        fraction = np.clip(after / np.maximum(turn, 1)[:, None], 0, 1)
        headings = np.where(turning, arrival_heading[:, None] + delta[:, None] * fraction, headings)
        headings = np.where(seated, goal_heading[:, None], headings)
        activities = np.where(turning, STANDING, activities)
        activities = np.where(sitting_down, STAND_TO_SIT, activities)
        return headings, activities


def _correlated_steps(mean, std, persistent, innovation, rng):
    """A ``propose`` for :meth:`FreeSpace.advance`: the AR(1) step first; redraws from the stationary N(0, 1).

    A patient whose persistent deviation runs into an obstacle changes course: the redraws of a
    refused step do not keep the persistent part.
    """

    def propose(rows=None, count=1):
        if rows is None:
            step = rng.standard_normal(mean.shape)
            step *= innovation
            step += persistent
            step *= std
            step += mean
            return step
        return redrawn_steps(mean, std, rows, count, rng)

    return propose


class _TurnLimit:
    """The generator's turn limit while walking, ``angle`` (rad per step), on a sample's steps and headings,
    and its turn on the spot at ``turn_in_place_rate`` (rad/s, steps of ``dt``) where the limit stops a
    sample (see the module docstring, "Turning")."""

    def __init__(self, angle: float, turn_in_place_rate: float, dt: float):
        self.angle = float(angle)
        self.cos, self.tan = float(np.cos(self.angle)), float(np.tan(min(self.angle, np.pi / 2)))
        self.turns = np.exp(1j * self.angle * np.array([-1.0, 1.0]))  # the rotations by -+ the angle
        self.turn_in_place_rate, self.dt = float(turn_in_place_rate), float(dt)

    def after(self, previous: np.ndarray) -> _LimitedSteps:
        """The limit on the steps after ``previous`` (N, 2), the steps just taken."""
        return _LimitedSteps(self, previous)

    def turn_on_the_spot(self, turns: np.ndarray) -> np.ndarray:
        """Standing points (R,) of turns on the spot through ``turns`` (R,, rad) at the generator's rate."""
        return turn_samples(turns, self.turn_in_place_rate, self.dt)

    def headings(self, headings: np.ndarray, bounded: np.ndarray, held: np.ndarray) -> np.ndarray:
        """``headings`` (S, n) with point k of ``bounded`` (S, n - 1; point k + 1) turning at most the angle
        from point k - 1 (k >= 1): a sharper turn is taken at the limit and the rest over the next
        points, as far as they turn at most the angle too; a point of ``held`` (S, n - 1; its own step is
        not taken) keeps the heading before it, and the others take their own."""
        wanted_turns = wrap_angle(np.diff(headings, axis=1))
        over = bounded & (np.abs(wanted_turns) > self.angle + 1e-12)
        rows = np.flatnonzero(over.any(axis=1))
        if not len(rows):
            return headings
        # The lag of each heading behind the wanted one: a bounded point turns the lag plus its wanted
        # turn, at most the angle; a held point turns not at all; any other point turns freely (no lag).
        turns, bounded, held, over = wanted_turns[rows], bounded[rows], held[rows], over[rows]
        violated = over.any(axis=0)
        lags = np.zeros((len(rows), headings.shape[1]))
        lag, lagging = np.zeros(len(rows)), False
        for k in range(headings.shape[1] - 1):
            if not lagging and not violated[k]:
                continue
            wanted = wrap_angle(lag + turns[:, k])
            beyond = np.abs(wanted) - self.angle
            lag = np.where(bounded[:, k], np.sign(wanted) * np.maximum(beyond, 0.0), np.where(held[:, k], wanted, 0.0))
            lags[:, k + 1] = lag
            lagging = bool(lag.any())
        limited = headings[rows] - lags
        result = headings.copy()
        result[rows] = limited
        return result


class _LimitedSteps:
    """The turn limit on one step of every sample after ``previous`` (N, 2): :meth:`limit_steps` the draws,
    :meth:`proposing` a room rule's ``propose``, then :meth:`taken` for what the limit did to the steps taken."""

    def __init__(self, limit: _TurnLimit, previous: np.ndarray):
        self.limit = limit
        self.before = _as_pairs(np.ascontiguousarray(previous))
        self.against = self.before.conj()
        self.bounded = np.abs(self.before) > MIN_STEP_M  # a step after a stop, or none, turns freely
        self.changed = None  # of the draws: rows, draws, limited steps, turns asked for

    def limit_steps(self, steps: np.ndarray) -> np.ndarray:
        """``steps`` (N, 2): a step longer than ``MIN_STEP_M`` that turns more than the angle from a previous
        step longer than ``MIN_STEP_M`` is replaced by its projection onto the ray turned the angle from the
        previous step towards it (zero where it points away from that ray: a stop). ``steps`` itself where
        no step changes, else a new array."""
        z = _as_pairs(np.ascontiguousarray(steps))
        relative = z * self.against  # |z| |before| exp(i (turn from before))
        if self.limit.angle < np.pi / 2:  # sharper: |Im| > tan(angle) Re, without the modulus
            sharp = np.abs(relative.imag) > self.limit.tan * relative.real
        else:
            sharp = relative.real < self.limit.cos * np.abs(relative)
        sharp &= self.bounded
        sharp = sharp.nonzero()[0]
        if len(sharp):
            step = z[sharp]
            long_enough = np.abs(step) > MIN_STEP_M
            sharp, step = sharp[long_enough], step[long_enough]
        if not len(sharp):
            return steps
        turn = relative[sharp]
        back = self.before[sharp]
        ray = back / np.abs(back) * self.limit.turns[(turn.imag >= 0).view(np.int8)]
        limited = z.copy()
        limited[sharp] = np.maximum((step * ray.conj()).real, 0.0) * ray
        self.changed = (sharp, step, limited[sharp], turn)
        return _as_rows(limited)

    def proposing(self, propose):
        """A ``propose`` for :meth:`FreeSpace.advance` whose draws obey the limit (the redraws of a refused
        step are the room rule's own, as its slide along a boundary is)."""

        def limited(rows=None, count=1):
            steps = propose(rows, count)
            return self.limit_steps(steps) if rows is None else steps

        return limited

    def taken(self, steps: np.ndarray):
        """Of the first draws the limit changed, those whose step taken (``steps``, (N, 2)) is the limited
        one (the room rule may take another): rows (R,), the draws (R, 2) and the turns they asked for
        (R,), and which of them the limit stopped (R,; a step no longer than ``MIN_STEP_M``)."""
        if self.changed is None:
            return None
        rows, drawn, limited, turn = self.changed
        kept = _as_pairs(np.ascontiguousarray(steps))[rows] == limited
        stopped = np.abs(limited[kept]) <= MIN_STEP_M
        turn = turn[kept]
        return rows[kept], _as_rows(drawn[kept]), np.abs(np.arctan2(turn.imag, turn.real)), stopped


def _held_for(refused: np.ndarray, steps: int) -> np.ndarray:
    """(S,) whether each sample was refused (H, S) at ``steps`` consecutive steps or more."""
    H = len(refused)
    if steps > H:
        return np.zeros(refused.shape[1], dtype=bool)
    run = refused[steps - 1 :].copy()  # the windows that end at step steps - 1, ..., H - 1
    for back in range(1, steps):
        run &= refused[steps - 1 - back : H - back]
    return run.any(axis=0)


def _path_headings(walk: np.ndarray, observed, heading: float | None, limit=None) -> np.ndarray:
    """Heading of each point (S, H+1) by the generator's rule
    (:func:`fallplan.patient.activities.step_headings`) applied to the sampled path smoothed at the
    scale of a step: step k taken as (s_{k-1} + 2 s_k + s_{k+1}) / 4.

    Each sampled step carries its own noise, which no patient steers (the headings of the raw
    steps turn more than the walks); the weighted mean of a step and its two neighbours keeps the
    path's turns over two steps and more. Before the first step the observed one counts (the
    first step again without it), after the last step the last again. A point whose own next step
    is no longer than ``MIN_STEP_M`` keeps the heading it had, ``heading`` (the patient's, or the
    first step's direction) before any, as a walk's point does: the smoothed direction of a step
    not taken (where the sample has arrived, stopped or creeps) is its neighbours'. With a
    :class:`_TurnLimit`, a point between two steps longer than ``MIN_STEP_M`` turns at most its angle
    (:meth:`_TurnLimit.headings`).
    """
    steps = np.diff(walk, axis=1)
    S, H = steps.shape[:2]
    padded = np.empty((S, H + 2, 2))
    padded[:, 1:-1] = steps
    padded[:, 0] = steps[:, 0] if observed is None else observed
    padded[:, -1] = steps[:, -1]
    smooth = 0.25 * padded[:, :-2] + 0.5 * padded[:, 1:-1] + 0.25 * padded[:, 2:]
    long_steps = _row_norm(steps) > MIN_STEP_M
    taken = long_steps & (_row_norm(smooth) > MIN_STEP_M)
    if heading is None:  # the earliest step taken, reversed
        heading = step_headings(smooth[:, ::-1], 0.0, taken[:, ::-1])[:, -1]
    headings = np.empty((S, H + 1))
    headings[:, :H] = step_headings(smooth, heading, taken)
    if limit is not None:
        bounded = long_steps[:, 1:] & long_steps[:, :-1]
        headings[:, :H] = limit.headings(headings[:, :H], bounded, ~taken[:, 1:])
    headings[:, H] = headings[:, H - 1]
    return headings


def _hold_last(values: np.ndarray, valid: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """(S, H): at each step the value of the latest valid step so far, ``initial`` (S,) before any."""
    S, H = valid.shape
    # Step-major (H, S), so that the running maximum runs along the samples.
    index = np.where(valid.T, np.arange(H)[:, None], -1)
    np.maximum.accumulate(index, axis=0, out=index)
    held = values.ravel()[np.maximum(index, 0) + np.arange(0, S * H, H)]
    return np.where(index >= 0, held, initial).T


def step_kinematics(positions: np.ndarray, dt: float, heading: float | None):
    """Heading, speed and turn rate of each sample point from the step that led to it."""
    steps = np.diff(positions, axis=1)
    length = _row_norm(steps)
    direction = np.arctan2(steps[..., 1], steps[..., 0])
    S, H = length.shape
    headings = np.empty((S, H + 1))
    headings[:, 0] = direction[:, 0] if heading is None else heading
    headings[:, 1:] = _hold_last(direction, length > 1e-3, headings[:, 0])
    speeds = np.concatenate([length[:, :1], length], axis=1) / dt
    turn_rates = np.concatenate([np.zeros((S, 1)), wrap_angle(np.diff(headings, axis=1)) / dt], axis=1)
    return headings, speeds, turn_rates
