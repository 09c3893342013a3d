"""The robot's reach field on room2."""

import numpy as np
import pytest

from fallplan.errors import ConfigError
from fallplan.robot import RobotReach


@pytest.fixture(scope="module")
def reach(room2):
    return RobotReach(room2, room2.robot_starts[0].walker.xy)


def test_arrival_grows_with_distance_and_respects_the_speed_limit(reach, room2):
    start = reach.start_xy
    near, far = start + np.array([-0.1, 0.5]), np.array([4.3, 5.5])
    times, lengths = reach.lookup(np.array([start, near, far]))
    assert times[0] < times[1] < times[2]
    assert lengths[2] >= np.linalg.norm(far - start) - 0.05  # a path is never shorter than the straight line
    assert times[2] >= lengths[2] / reach.max_speed


def test_furniture_and_outside_are_unreachable(reach, room2):
    bed = next(f for f in room2.furniture if f.name == "bed").polygon.mean(axis=0)
    times, _ = reach.lookup(np.array([bed, [1.0, 1.0], [20.0, 20.0]]))
    assert np.all(np.isinf(times))


def test_feasibility(reach):
    target = reach.start_xy + np.array([-1.0, 1.0])
    time, _ = reach.lookup(target[None])
    assert reach.feasible([[*target, time[0] + 0.1]])[0]
    assert not reach.feasible([[*target, time[0] - 0.1]])[0]


def test_start_inside_furniture_is_an_error(room2):
    bed = next(f for f in room2.furniture if f.name == "bed").polygon.mean(axis=0)
    with pytest.raises(ConfigError, match="inside furniture"):
        RobotReach(room2, bed)
