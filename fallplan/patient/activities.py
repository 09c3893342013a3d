"""From walking waypoints to a full trajectory: rising, turning, walking, turning, sitting down."""

from __future__ import annotations

import numpy as np

from fallplan.fallrisk import SIT_TO_STAND, STAND_TO_SIT, STANDING, WALKING
from fallplan.trajectory import Trajectory, rising_samples, sitting_samples, turn_samples, wrap_angle

#: The arrival step (m per sample, 0.1 m/s at dt = 0.5 s): a shorter step is not walking. One rule
#: on both sides of the prediction, from this one constant:
#:
#: - headings: a step shorter than this does not turn the body (the patient shuffles or creeps;
#:   the direction of a step of a few millimetres is noise of the solver, and taking it as the
#:   heading gave walking turn rates up to 2 pi rad/s);
#: - the generator (:func:`arrive`): the solver's optimum creeps the last centimetres to its
#:   exact goal and shuffles where it waits by a support, in steps of millimetres to a few
#:   centimetres, and with time to spare before its fixed horizon it may pass the goal, wait by a
#:   support and come back. The walk ends where the patient has first come within
#:   :func:`arrival_radius` of the goal (the goal jitter plus this), at the end of its last step of
#:   at least this length; shorter steps are held
#:   still (the patient stands, then takes one longer step) where the limits allow it; and a
#:   waypoint whose steps before and after are both shorter than this is standing, not walking
#:   (:func:`walking_points`). The walk ends where the patient can stand still within the
#:   acceleration limit (its last step at most :func:`stop_step`): where the solver reaches the
#:   arrival radius at speed, the walk follows its slowing-down (past the goal, typically) to there;
#: - the sampler (:mod:`fallplan.prediction.sampler`): a sample's heading follows its path, smoothed
#:   at the scale of a step, by :func:`step_headings`, held where a step is shorter than this, and
#:   a sample stops where it has first come within :func:`arrival_radius` of its goal.
MIN_STEP_M = 0.05


def arrival_radius(goal_jitter: float) -> float:
    """Distance (m) from the goal at which a walk has arrived: the goal's jitter plus ``MIN_STEP_M``.

    The generated goal lies anywhere within ``goal_jitter`` of the place's goal pose; the solver
    comes that close and then takes its time over the rest (see ``MIN_STEP_M``).
    """
    return float(goal_jitter) + MIN_STEP_M


def stop_step(max_acceleration: float, dt: float) -> float:
    """Longest step (m) after which the patient can stand still within ``max_acceleration``.

    From a step of ``s`` metres per ``dt`` to standing the patient decelerates by ``s / dt**2``:
    the walk's last step must be no longer than ``max_acceleration * dt**2`` (0.15 m for the
    default 0.6 m/s^2 and 0.5 s).
    """
    return float(max_acceleration) * float(dt) ** 2


def arrive(
    waypoints: np.ndarray, hold: float = MIN_STEP_M, radius: float = MIN_STEP_M, stop: float = np.inf
) -> np.ndarray:
    """The walk as the patient walks it: short steps held still, ending where it has arrived and can stop.

    Each waypoint closer than ``hold`` (m) to the position held so far stays there (with the
    default, every step of the result is 0 or at least ``MIN_STEP_M`` long). The patient has
    arrived at the first waypoint within ``radius`` (m, at least ``MIN_STEP_M``;
    :func:`arrival_radius`) of the goal, the last of ``waypoints``. The walk ends at the first
    waypoint from there on whose last step is at most ``stop`` (m, :func:`stop_step`): the
    patient stands still after it within the acceleration limit, and where it arrives at speed it
    walks on along the solver's slowing-down (which passes the goal, typically) until it can. It
    ends at the end of its last step of at least ``MIN_STEP_M`` up to there where that step is at
    most ``stop`` too (the creep after it is not walked), else at its last step that moves. What
    the solver does after that (it waits by a support and steps back, or creeps the last
    centimetres, until its fixed horizon requires the exact goal) is not walked. Without a
    ``stop`` the walk ends where it has arrived (the stop is not limited).
    """
    held = np.array(waypoints, dtype=float)
    for k in range(1, len(held)):
        if np.linalg.norm(held[k] - held[k - 1]) < hold:
            held[k] = held[k - 1]
    radius = max(radius, MIN_STEP_M)  # the last waypoint is within MIN_STEP_M of the goal
    near = np.linalg.norm(held[1:] - np.asarray(waypoints[-1], dtype=float), axis=1) < radius
    arrival = int(np.argmax(near)) + 1
    step = np.append(0.0, np.linalg.norm(np.diff(held, axis=0), axis=1))  # step[k]: the step into waypoint k
    for end in range(arrival, len(held)):
        stepped = np.flatnonzero(step[1 : end + 1] >= MIN_STEP_M)
        moved = np.flatnonzero(step[1 : end + 1] > 0)
        for last in (stepped, moved):
            if len(last) and step[last[-1] + 1] <= stop:
                return held[: last[-1] + 2]
        if not len(moved):
            return held[: end + 1]
    return held


def walking_points(waypoints: np.ndarray) -> np.ndarray:
    """Whether each waypoint walks: not when its steps before and after are both shorter than ``MIN_STEP_M``.

    ``waypoints`` (n, 2), or many walks at once (..., n, 2). The first waypoint has no step before
    it and the last none after (both count as 0).
    """
    steps = np.diff(np.asarray(waypoints, dtype=float), axis=-2)
    length = np.sqrt(steps[..., 0] * steps[..., 0] + steps[..., 1] * steps[..., 1])
    none = np.zeros(length.shape[:-1] + (1,))
    before = np.concatenate([none, length], axis=-1)
    after = np.concatenate([length, none], axis=-1)
    return (before >= MIN_STEP_M) | (after >= MIN_STEP_M)


def motion_headings(waypoints: np.ndarray, initial_heading: float) -> np.ndarray:
    """Heading of each waypoint: the direction of its next step of at least ``MIN_STEP_M``; a
    waypoint whose next step is shorter keeps the previous heading (the last one too)."""
    headings = np.empty(len(waypoints))
    headings[:-1] = step_headings(np.diff(waypoints, axis=0), initial_heading)
    headings[-1:] = headings[-2] if len(waypoints) > 1 else initial_heading
    return headings


def step_headings(steps: np.ndarray, initial_heading, taken: np.ndarray | None = None) -> np.ndarray:
    """The heading rule, for walks (n, 2) or many at once (..., n, 2): at each step, the direction of
    the latest step so far longer than ``MIN_STEP_M``; ``initial_heading`` (scalar or (...)) before any.

    A shorter step does not turn the body (see ``MIN_STEP_M``); the generator's walks
    (:func:`motion_headings`) and the predicted samples (:mod:`fallplan.prediction.sampler`) face
    where they are going by this one rule. ``taken`` (..., n), optional: which steps are longer than
    ``MIN_STEP_M`` where ``steps`` are directions of other steps (the sampler's smoothed path: the
    direction is the smoothed step's, whether it turns the body is the step's own length).
    """
    steps = np.asarray(steps, dtype=float)
    n = steps.shape[-2]
    turns = np.sqrt(steps[..., 0] * steps[..., 0] + steps[..., 1] * steps[..., 1]) > MIN_STEP_M
    if taken is not None:
        turns = np.asarray(taken, dtype=bool)
    latest = np.where(turns, np.arange(n), -1)
    np.maximum.accumulate(latest, axis=-1, out=latest)
    direction = np.arctan2(steps[..., 1], steps[..., 0])
    held = np.take_along_axis(direction, np.maximum(latest, 0), axis=-1)
    return np.where(latest >= 0, held, np.asarray(initial_heading, dtype=float)[..., None])


def turn_while_standing(headings: np.ndarray, walks: np.ndarray, rate: float, dt: float) -> np.ndarray:
    """Headings where a patient who stops within the walk turns on the spot towards its next step.

    In each run of standing waypoints (``walks`` False) between two walking ones, the heading turns
    from the one before the run towards the one after it at ``rate`` rad/s, as the turns on the spot
    at the start and the goal do; what the run is too short for is left to the first step after it.
    ``headings`` and ``walks`` (n,), or many walks at once (..., n); the first waypoint is never
    turned (a run that starts after it turns from it) and a run that reaches the end is not turned.
    """
    headings = np.array(headings, dtype=float)
    walks = np.asarray(walks, dtype=bool)
    n = headings.shape[-1]
    anchors = walks.copy()
    anchors[..., 0] = True
    walks_later = np.logical_or.accumulate(walks[..., ::-1], axis=-1)[..., ::-1]
    inside = walks_later & ~anchors  # standing, with a walking waypoint after it
    if not inside.any():
        return headings
    # Only the walks with such a run (of many walks, few stop on the way).
    rows = inside.reshape(-1, n).any(axis=1)
    flat, walks, anchors, inside = (a.reshape(-1, n)[rows] for a in (headings, walks, anchors, inside))
    index = np.arange(n)
    before = np.where(anchors, index, 0)
    np.maximum.accumulate(before, axis=-1, out=before)
    after = np.where(walks, index, n - 1)[:, ::-1]
    after = np.minimum.accumulate(after, axis=-1)[:, ::-1]
    offsets = (n * np.arange(len(flat)))[:, None]
    start = flat.ravel()[before + offsets]
    delta = wrap_angle(flat.ravel()[after + offsets] - start)
    turned = np.minimum(rate * dt * (index - before), np.abs(delta))
    turned = np.where(inside, start + np.sign(delta) * turned, flat)
    result = headings.reshape(-1, n)
    result[rows] = turned
    return result.reshape(headings.shape)


def _turn(from_heading: float, to_heading: float, rate: float, dt: float) -> np.ndarray:
    """Headings of a turn on the spot at ``rate`` rad/s, excluding the starting heading."""
    delta = float(wrap_angle(to_heading - from_heading))
    n = int(turn_samples(delta, rate, dt))
    return from_heading + delta * np.arange(1, n + 1) / max(n, 1)


def assemble_trajectory(
    waypoints: np.ndarray,
    dt: float,
    start_heading: float,
    goal_heading: float | None,
    sit_at_start: bool,
    sit_at_goal: bool,
    sit_to_stand_duration: float,
    stand_to_sit_duration: float,
    turn_rate: float,
    turn_at_start: bool = True,
    t0: float = 0.0,
) -> dict:
    """Arrays of a full trajectory at step ``dt`` around the walking ``waypoints``.

    Returns a dict with ``t, xy, heading, speed, turn_rate, activity`` (see
    :class:`fallplan.trajectory.Trajectory`).
    """
    xy, heading, activity = [], [], []

    def hold(position, headings, code):
        for value in headings:
            xy.append(position)
            heading.append(value)
            activity.append(code)

    start, goal = waypoints[0], waypoints[-1]
    walk_headings = motion_headings(waypoints, start_heading)
    if sit_at_start:
        hold(start, [start_heading] * rising_samples(sit_to_stand_duration, dt), SIT_TO_STAND)
    if turn_at_start:
        if not sit_at_start:
            hold(start, [start_heading], STANDING)
        hold(start, _turn(start_heading, walk_headings[0], turn_rate, dt), STANDING)
    first_walking = 1 if xy else 0  # the start sample is already there
    walks = walking_points(waypoints)
    walk_headings = turn_while_standing(walk_headings, walks, turn_rate, dt)
    for k in range(first_walking, len(waypoints)):
        hold(waypoints[k], [walk_headings[k]], WALKING if walks[k] else STANDING)
    final_heading = heading[-1]
    if sit_at_goal and goal_heading is not None:
        hold(goal, _turn(final_heading, goal_heading, turn_rate, dt), STANDING)
        hold(goal, [heading[-1]] * sitting_samples(stand_to_sit_duration, dt), STAND_TO_SIT)
    else:
        hold(goal, [final_heading], STANDING)

    xy = np.array(xy, dtype=float)
    heading = wrap_angle(np.array(heading, dtype=float))
    t = t0 + dt * np.arange(len(xy))
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1) / dt
    speed = np.append(step, 0.0)
    rate = np.append(0.0, wrap_angle(np.diff(heading)) / dt)
    return {
        "t": t,
        "xy": xy,
        "heading": heading,
        "speed": speed,
        "turn_rate": rate,
        "activity": np.array(activity, dtype=np.int8),
    }


def make_trajectory(arrays: dict, start: str, goal: str, aided: bool, metadata: dict) -> Trajectory:
    return Trajectory(**arrays, start=start, goal=goal, aided=aided, metadata=metadata)
