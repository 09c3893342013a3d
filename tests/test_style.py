"""The walking-style setting of the patient generator."""

import numpy as np
import pytest

from fallplan.errors import ConfigError
from fallplan.patient import GeneratorConfig, PatientMotionGenerator
from fallplan.patient.config import DEFAULT_STYLE, HESITANT, WalkingStyle
from fallplan.patient.style import restyle


def test_style_config_round_trip_and_errors():
    config = GeneratorConfig.from_dict({"style": "hesitant"})
    assert config.style == HESITANT
    assert GeneratorConfig.from_dict(config.to_dict()) == config
    assert "style" not in GeneratorConfig().to_dict()  # default manifests stay as they were
    custom = GeneratorConfig.from_dict({"style": {"speed_variation": 0.2, "pause_rate": 0}})
    assert custom.style == WalkingStyle(speed_variation=0.2)
    with pytest.raises(ConfigError, match="unknown preset"):
        GeneratorConfig.from_dict({"style": "sprinting"})
    with pytest.raises(ConfigError, match="speed_variation"):
        GeneratorConfig.from_dict({"style": {"speed_variation": 1.5}})


def test_restyle_keeps_the_path_and_slows_down():
    t = np.linspace(0, 1, 21)
    waypoints = np.column_stack([3 * t, np.sin(2 * t)])
    rng = np.random.default_rng(0)
    restyled = restyle(waypoints, 0.5, WalkingStyle(speed_variation=0.4, pause_rate=0.2), 0.6, 0.6, rng)
    assert len(restyled) > len(waypoints)
    np.testing.assert_array_equal(restyled[[0, -1]], waypoints[[0, -1]])
    dense = np.column_stack([3 * np.linspace(0, 1, 5001), np.sin(2 * np.linspace(0, 1, 5001))])
    off_path = np.min(np.linalg.norm(restyled[:, None] - dense[None], axis=2), axis=1)
    assert off_path.max() < 0.01
    speed = np.linalg.norm(np.diff(restyled, axis=0), axis=1)
    assert speed.max() <= np.linalg.norm(np.diff(waypoints, axis=0), axis=1).max() + 1e-3
    assert np.sum(speed < 1e-4) >= 1  # a pause
    assert restyle(waypoints, 0.5, DEFAULT_STYLE, 0.6, 0.6, rng) is not None


def test_a_hesitant_walk_is_slower_on_the_same_route(room2):
    default = PatientMotionGenerator(room2, check_with_scenegraph=False).generate("Bed_L", "Main Door", seed=0)
    hesitant = PatientMotionGenerator(room2, GeneratorConfig(style=HESITANT), check_with_scenegraph=False).generate(
        "Bed_L", "Main Door", seed=0
    )
    assert len(hesitant) > len(default)
    np.testing.assert_allclose(hesitant.xy[-1], default.xy[-1])
    assert hesitant.path_length() == pytest.approx(default.path_length(), rel=0.05)


@pytest.mark.parametrize(("start", "goal", "seed"), [("Bed_L", "Toilet", 100), ("Sink-Bath", "Bed_L", 103)])
def test_a_hesitant_walk_keeps_every_limit_the_generator_checks(room2, start, goal, seed):
    """Draws whose full-depth re-timing breaks a limit (these two did: 0.6-0.9 m/s^2 against 0.6) are
    weakened until the walk passes; checked here independently of ``check_walk``."""
    from fallplan.fallrisk import WALKING
    from fallplan.room import RoomGeometry
    from fallplan.trajectory import densify

    config = GeneratorConfig(style=HESITANT)
    trajectory = PatientMotionGenerator(room2, config, check_with_scenegraph=False).generate(start, goal, seed=seed)
    walking = np.flatnonzero(trajectory.activity == WALKING)
    walk = trajectory.xy[walking[0] - 1 : walking[-1] + 1]
    steps = np.diff(walk, axis=0)
    velocity = np.vstack([np.zeros((1, 2)), steps / config.dt])
    assert np.linalg.norm(steps, axis=1).max() / config.dt <= trajectory.metadata["max_speed"] * (1 + 1e-4) + 1e-6
    assert np.linalg.norm(np.diff(velocity, axis=0), axis=1).max() / config.dt <= config.max_acceleration * (1 + 1e-4)
    long = np.linalg.norm(steps, axis=1) > 0.05
    a, b = steps[:-1][long[:-1] & long[1:]], steps[1:][long[:-1] & long[1:]]
    cosine = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    assert np.arccos(np.clip(cosine, -1, 1)).max() <= config.max_turn_rate * config.dt + 1e-3
    points = densify(walk, 10)
    away = (np.linalg.norm(points - walk[0], axis=1) > 0.6) & (np.linalg.norm(points - walk[-1], axis=1) > 0.6)
    clearance = RoomGeometry(room2).min_signed_distance(points)
    assert clearance.min() > 0 and clearance[away].min() >= config.unaided.clearance - 2e-3


def test_a_retiming_on_the_vertices_turns_the_plans_corners_where_the_plan_does():
    from fallplan.patient.style import draw_style, retime

    corner = np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0], [0.6, 0.3], [0.6, 0.6]])  # a right angle at (0.6, 0)
    style = WalkingStyle(speed_variation=0.4)
    draw = draw_style(2.0, 0.5, style, 0.6, 0.6, np.random.default_rng(3))
    plain, on_vertices = retime(corner, 0.5, style, draw), retime(corner, 0.5, style, draw, on_vertices=True)
    assert len(plain) == len(on_vertices) > len(corner)
    assert not np.any(np.all(plain == corner[2], axis=1))  # the chords cut the corner
    for vertex in corner:
        assert np.any(np.all(on_vertices == vertex, axis=1))
