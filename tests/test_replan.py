"""A replan on room2 with the real models: the risk metric changes the decision; bad input is refused."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.special import logsumexp

from fallplan import risk
from fallplan.errors import ConfigError
from fallplan.fallrisk import SIT_TO_STAND, WALKING
from fallplan.planning.handoff_rule import AUTHORS_REACH_M, HandoffRule, line_of_sight_for
from fallplan.planning.objective import ObjectiveConfig, evaluate_candidates
from fallplan.planning.planners import make_planner
from fallplan.robot import ConfigurationSpace, RobotMotionPlanner
from fallplan.room import RoomGeometry
from fallplan.sim.replan import STAGES, ReplanConfig, Replanner
from fallplan.trajectory import rising_samples

#: The case below was built with the authors' planning reach, under which the tails separate clearly.
AUTHORS = ObjectiveConfig(handoff=HandoffRule(reach_m=AUTHORS_REACH_M))


@pytest.fixture(scope="module")
def space(room2):
    return ConfigurationSpace(RoomGeometry(room2))


#: The patient's first observed positions: up from Bed_R and walking past the bed's foot, where the
#: paths to the toilet and to the main door part.
WALKED = ((5.5, 4.5), (5.5, 4.05), (5.47, 3.65))


def past_the_bed(room2, bed_r_fields, space, method, robot=None, objective=None):
    """Bed_R, the patient past the bed's foot, the intent at the room's prior (Toilet 0.3, Main Door 0.7)."""
    _, fields, _ = bed_r_fields
    replanner = Replanner(room2, fields, make_planner(method, objective), "Bed_R", robot=robot, space=space)
    state = replanner.initial_state()
    for xy in WALKED:
        state = replanner.observe(state, xy)
    assert replanner.at_start(state.observed) is None  # the patient has left the start: the samples walk
    prior = room2.goals_of("Bed_R")
    log_prior = np.log(np.array([prior.get(g, 1e-12) for g in replanner.goals]))
    return replanner, replace(state, log_posterior=log_prior - logsumexp(log_prior))


def replan(setup, robot_pose, **kwargs):
    replanner, state = setup
    return replanner.replan(state, robot_pose, **kwargs)[1]


def tail_weights(z, weights, alpha):
    """Each sample's share of the worst ``alpha`` of the weight, ties at the VaR split by weight (as in CVaR)."""
    z, weights = np.asarray(z, float), np.asarray(weights, float) / np.sum(weights)
    var = risk.value_at_risk(z, alpha, weights)
    above, tied = z > var, z == var
    share = np.where(above, weights, 0.0)
    share[tied] = (alpha - share.sum()) * weights[tied] / weights[tied].sum()
    return share / alpha


def test_cvar_planners_choose_differently_when_one_goal_carries_the_tail(room2, bed_r_fields, space):
    robot_start = room2.robot_starts[0].robot
    sight = line_of_sight_for(room2)
    shares, gains, differs = [], {"cvar": [], "mean_cvar": [], "expected": []}, {"cvar": [], "mean_cvar": []}
    # Several predictions (seeds): CEM is a stochastic search, and on one prediction it may stop in
    # a basin a little worse than another planner's choice; the claims hold on average over them.
    for seed in (0, 1, 2, 3):
        plans = {
            m: replan(past_the_bed(room2, bed_r_fields, space, m, objective=AUTHORS), robot_start, seed=seed)
            for m in ("expected", "cvar", "mean_cvar")
        }
        scores = plans["expected"].scores  # the same seed: every planner sees the same prediction
        assert np.all(plans["expected"].prediction.activities[:, 1] == WALKING)
        for plan in plans.values():
            np.testing.assert_array_equal(plan.scores.unaided, scores.unaided)
        # The case: over the first seconds, when the walker can arrive, the worst 30 % of the fall
        # scores lean to one goal's samples (more than that goal's 0.3 of the weight): the toilet's,
        # through the bathroom door. Scores tie often (the grid's factors), so the atom at the VaR is
        # split by weight, as CVaR splits it.
        goals = np.asarray(scores.goal_index)
        toilet = plans["expected"].prediction.goals.index("Toilet")
        assert np.sum(np.asarray(scores.weights)[goals == toilet]) == pytest.approx(0.3)
        for step in range(3, 10):  # 1.5 ... 4.5 s
            shares.append(tail_weights(scores.unaided[:, step], scores.weights, 0.3)[goals == toilet].sum())

        chosen = {m: p.intervention for m, p in plans.items()}
        assert all(c is not None for c in chosen.values())
        for metric in ("cvar", "mean_cvar"):
            difference = np.abs(chosen[metric].xyt - chosen["expected"].xyt)
            differs[metric].append(bool(np.linalg.norm(difference[:2]) > 0.05 or difference[2] > 0.1))
        for metric, rival in (("cvar", "expected"), ("mean_cvar", "expected"), ("expected", "cvar")):
            own, other = evaluate_candidates(
                scores, np.array([chosen[metric].xyt, chosen[rival].xyt]), replace(AUTHORS, metric=metric), sight=sight
            )
            gains[metric].append((other - own) / abs(other))
    assert np.mean(shares) > 0.6, np.round(shares, 3)
    # The risk metric changes the decision: on most predictions each CVaR planner's choice differs
    # from the expected planner's (on this prediction set the expected cost of the door's and of the
    # toilet's hand-off are close, and its CEM lands on either).
    for metric, changed in differs.items():
        assert np.mean(changed) >= 0.5, (metric, changed)
    # Each CVaR choice is better on its own metric than the expected planner's.
    for metric in ("cvar", "mean_cvar"):
        assert np.mean(gains[metric]) > 0, (metric, np.round(gains[metric], 4))
    # The expected planner's choice is as good on the expected cost as the CVaR planner's, to within
    # its CEM's reach: here the two hand-offs' expected costs differ by under 1 %, and its search
    # stops that close to the better one.
    assert np.mean(gains["expected"]) > -0.01, np.round(gains["expected"], 4)


def test_replan_with_the_robot_plan(room2, bed_r_fields, space):
    robot = RobotMotionPlanner(room2, space=space)
    plan = replan(
        past_the_bed(room2, bed_r_fields, space, "mean_cvar", robot=robot), room2.robot_starts[0].robot, seed=1
    )
    assert set(plan.latency_s) == set(STAGES)
    assert plan.intervention is not None
    assert plan.robot_plan is not None, plan.robot_plan_error
    assert plan.robot_plan.arrival_time <= plan.intervention.t + 1e-6
    np.testing.assert_allclose(plan.robot_plan.walker[-1], [plan.intervention.x, plan.intervention.y], atol=0.02)


def test_same_seed_same_decision(room2, bed_r_fields, space):
    a = replan(past_the_bed(room2, bed_r_fields, space, "mean_cvar"), room2.robot_starts[0].robot, seed=5)
    b = replan(past_the_bed(room2, bed_r_fields, space, "mean_cvar"), room2.robot_starts[0].robot, seed=5)
    np.testing.assert_array_equal(a.intervention.xyt, b.intervention.xyt)


@pytest.mark.parametrize(("xy", "match"), [((np.nan, 3.0), "finite"), ((20.0, 20.0), "outside"), ((4.0,), "2 finite")])
def test_bad_observations(room2, bed_r_fields, space, xy, match):
    replanner, state = past_the_bed(room2, bed_r_fields, space, "expected")
    with pytest.raises(ConfigError, match=match):
        replanner.observe(state, xy)


def test_bad_setups(room2, bed_r_fields, space):
    _, fields, _ = bed_r_fields
    with pytest.raises(ConfigError, match="start 'Nowhere'"):
        Replanner(room2, fields, make_planner("expected"), "Nowhere", space=space)
    with pytest.raises(ConfigError, match="aided"):
        Replanner(room2, {"unaided": fields["unaided"]}, make_planner("expected"), "Bed_R", space=space)
    with pytest.raises(ConfigError, match="no goals"):
        Replanner(room2, fields, make_planner("expected"), "Toilet", space=space)  # trained on Bed_R's goals only
    with pytest.raises(ConfigError, match="unknown method"):
        make_planner("optimistic")
    with pytest.raises(ConfigError, match="alpha"):
        ObjectiveConfig(alpha=1.5)
    with pytest.raises(ConfigError, match="samples_per_goal"):
        ReplanConfig(samples_per_goal=0)
    replanner = Replanner(room2, fields, make_planner("expected"), "Bed_R", space=space)
    with pytest.raises(ConfigError, match="no observation"):
        replanner.replan(replanner.initial_state(), room2.robot_starts[0].robot)
    state = replanner.observe(replanner.initial_state(), room2.place("Bed_R").start.pose.xy)
    with pytest.raises(ConfigError, match="robot's start"):
        replanner.replan(state, (5.56, 5.11, 0.0))  # inside the bed


def test_negative_weights_and_empty_predictions_are_refused(bed_r_fields, room2, space):
    from fallplan.planning.objective import HandoffScores

    plan = replan(past_the_bed(room2, bed_r_fields, space, "expected"), room2.robot_starts[0].robot, seed=0)
    s = plan.scores
    with pytest.raises(ConfigError, match="weights"):
        HandoffScores(s.positions, s.times, -s.weights, s.unaided, s.aided)
    with pytest.raises(ConfigError, match="empty"):
        HandoffScores(s.positions[:0], s.times, s.weights[:0], s.unaided[:0], s.aided[:0])
    with pytest.raises(ValueError, match="weights"):
        risk.cvar(np.array([1.0, 2.0]), 0.3, np.array([1.0, -1.0]))


def test_replans_predict_by_the_room_rule_and_on_the_activity_timeline(room2, bed_r_fields, space):
    _, fields, _ = bed_r_fields
    replanner = Replanner(room2, fields, make_planner("expected"), "Bed_R", space=space)
    assert replanner.free_space is Replanner(room2, fields, make_planner("cvar"), "Bed_R", space=space).free_space
    state = replanner.observe(replanner.initial_state(), room2.place("Bed_R").start.pose.xy)
    _, record = replanner.replan(state, room2.robot_starts[0].robot, seed=0)
    prediction = record.prediction
    rising = rising_samples(replanner.sampler.activities.sit_to_stand_duration, replanner.config.dt)
    assert np.all(prediction.activities[:, :rising] == SIT_TO_STAND)  # the patient is still seated
    assert np.all(prediction.positions[:, :rising] == prediction.positions[:, :1])
    assert replanner.free_space.violations(prediction.positions) == (0, 0)
    # Walking on: no sample rises again, and still none enters an obstacle.
    for xy in WALKED[1:]:
        state = replanner.observe(state, xy)
    _, record = replanner.replan(state, room2.robot_starts[0].robot, seed=0)
    assert not np.any(record.prediction.activities == SIT_TO_STAND)
    assert replanner.free_space.violations(record.prediction.positions) == (0, 0)
