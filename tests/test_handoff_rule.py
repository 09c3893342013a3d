"""The hand-off rule: no hand-off across a wall, in planning and in execution, and both agree on when."""

from dataclasses import replace

import numpy as np
import pytest

from fallplan.errors import ConfigError
from fallplan.planning.handoff_rule import (
    AUTHORS_REACH_M,
    HandoffRule,
    line_of_sight_for,
    within_reach,
)
from fallplan.planning.objective import HandoffScores, ObjectiveConfig, evaluate_candidates, handoff_steps
from fallplan.robot.motion import RobotPlan
from fallplan.sim.replan import ReplanState, Target
from fallplan.sim.scenario import patient_takes_walker

#: A free walker cell and a valid patient position on either side of room2's x = 5.25 wall, 0.39 m apart.
WALKER, PATIENT = np.array([5.51, 2.88]), np.array([5.12, 2.90])
H = 8
TIMES = 0.5 * np.arange(H + 1)


def one_path(xy):
    """A single predicted sample along ``xy`` (H+1, 2), with flat scores."""
    xy = np.asarray(xy, dtype=float)
    unaided = np.ones((1, H + 1))
    return HandoffScores(xy[None], TIMES, np.ones(1), unaided, np.full((1, H + 1, H + 1), 0.5))


def parked_plan(walker_xy, arrival: float = 0.5) -> RobotPlan:
    """A plan whose walker comes from 1 m away and stands at ``walker_xy`` from ``arrival`` on."""
    walker_xy = np.asarray(walker_xy, dtype=float)
    walker = np.vstack([walker_xy + [0.0, 1.0], walker_xy])
    base = np.column_stack([walker - [0.0, 0.6], np.full(2, np.pi / 2)])
    return RobotPlan(np.array([0.0, arrival]), base, walker, 0.0)


def test_the_wall_case_is_rejected_in_planning_and_in_execution(room2):
    sight = line_of_sight_for(room2)
    assert np.linalg.norm(WALKER - PATIENT) < HandoffRule().reach_m
    assert not within_reach(HandoffRule(), sight, PATIENT[None], WALKER[None])[0]
    assert within_reach(HandoffRule(line_of_sight=False), sight, PATIENT[None], WALKER[None])[0]
    # Planning: a patient standing there the whole horizon never takes a walker behind the wall.
    scores = one_path(np.repeat(PATIENT[None], H + 1, axis=0))
    candidate = np.array([[*WALKER, 0.5]])
    assert handoff_steps(scores, candidate, HandoffRule(), sight)[0, 0] == H + 1
    assert handoff_steps(scores, candidate, HandoffRule(line_of_sight=False))[0, 0] == 1
    config = ObjectiveConfig(metric="expected")
    blocked = evaluate_candidates(scores, candidate, config, sight=sight)[0]
    assert blocked == pytest.approx(float(scores.unaided.sum()))  # as if the walker never came
    # Execution: the walker placed there, the patient beside the wall: no hand-off.
    state = ReplanState(np.empty((0, 2)), np.zeros(1), Target(*WALKER, 0.5), parked_plan(WALKER), 0.0)
    assert not patient_takes_walker(HandoffRule(), sight, state, PATIENT, 2.0)
    assert patient_takes_walker(HandoffRule(line_of_sight=False), sight, state, PATIENT, 2.0)
    # On the walker's side of the wall the same distance is fine.
    assert patient_takes_walker(HandoffRule(), sight, state, WALKER + [0.3, 0.1], 2.0)


def test_furniture_blocks_but_a_seated_patient_reaches_out(room2):
    sight = line_of_sight_for(room2)
    # Beside the bed's corner, the handle below it: the segment cuts the corner of the bed.
    patient, handle = np.array([[4.70, 4.80]]), np.array([[5.00, 4.62]])
    assert not sight.is_blocked(np.vstack([patient, handle])).any()
    assert not within_reach(HandoffRule(), sight, patient, handle)[0]
    # Seated on the bed's edge (inside its footprint), the patient reaches a handle in front.
    seated, front = np.array([[5.5, 4.78]]), np.array([[5.5, 4.40]])
    assert sight.is_blocked(seated)[0]
    assert within_reach(HandoffRule(), sight, seated, front)[0]
    assert not within_reach(HandoffRule(body_radius_m=0.0), sight, seated, front)[0]


@pytest.mark.parametrize("wait_for_t_i", [True, False])
def test_planning_and_execution_agree_on_the_handoff_step(room2, wait_for_t_i):
    """On random (walker plan, patient path) pairs the objective's hand-off step is the executed one."""
    sight = line_of_sight_for(room2)
    rule = HandoffRule(wait_for_t_i=wait_for_t_i)
    rng = np.random.default_rng(7)
    lower, upper = room2.bounds
    agreed, handoffs = 0, 0
    for _ in range(300):
        walker = rng.uniform(lower, upper)
        if sight.is_blocked(walker[None])[0]:
            continue
        start = walker + rng.normal(0, 0.8, 2)
        path = start + np.cumsum(rng.normal(0, 0.25, (H + 1, 2)), axis=0)
        path[0] = start
        t_i = rng.choice(TIMES[1:])
        arrival = rng.uniform(0.1, t_i) if rng.random() < 0.8 else t_i
        scores = one_path(path)
        planned = handoff_steps(scores, np.array([[*walker, t_i]]), rule, sight, placed_from=[arrival])[0, 0]
        plan = parked_plan(walker, arrival)
        state = ReplanState(np.empty((0, 2)), np.zeros(1), Target(*walker, t_i), plan, 0.0)
        executed = next((i for i in range(H + 1) if patient_takes_walker(rule, sight, state, path[i], TIMES[i])), H + 1)
        assert planned == executed, (walker, path, t_i, arrival)
        agreed += 1
        handoffs += executed <= H
    assert agreed > 150 and handoffs > 20  # the pairs exercise both outcomes


def test_named_reach_and_bad_rules():
    assert replace(HandoffRule(), reach_m=AUTHORS_REACH_M).reach_m == pytest.approx(np.sqrt(0.4))
    with pytest.raises(ConfigError, match="reach_m"):
        HandoffRule(reach_m=0.0)
    with pytest.raises(ConfigError, match="body_radius_m"):
        HandoffRule(body_radius_m=1.0)
    with pytest.raises(ConfigError, match="line_of_sight"):
        within_reach(HandoffRule(), None, PATIENT[None], WALKER[None])
