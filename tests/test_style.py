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
