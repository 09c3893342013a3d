"""The robot's reach field on room2: the lattice of (walker cell, heading) and its shortest paths."""

import numpy as np
import pytest

from fallplan.errors import ConfigError
from fallplan.robot import ConfigurationSpace, RobotReach
from fallplan.robot.reach import FOOTPRINT_BOXES, WALKER_OFFSET_M
from fallplan.room import RoomGeometry


@pytest.fixture(scope="module")
def space(room2):
    return ConfigurationSpace(RoomGeometry(room2))


@pytest.fixture(scope="module")
def reach(room2, space):
    return RobotReach(room2, room2.robot_starts[0].robot, space=space)


def test_arrival_grows_with_distance_and_respects_the_speed_limit(reach):
    start = reach.space.cells[reach.start_node // len(reach.space.headings)]  # the lattice's start, next to the robot's
    assert np.linalg.norm(start - reach.start_xy) < 0.2
    near, far = start + np.array([-0.2, 0.0]), np.array([4.3, 5.5])
    times, lengths = reach.lookup(np.array([start, near, far]))
    assert times[0] < times[1] < times[2] < np.inf
    assert lengths[2] >= np.linalg.norm(far - start) - 0.05  # a path is never shorter than the straight line
    assert times[2] >= lengths[2] / reach.max_speed


def test_furniture_and_outside_are_unreachable(reach, room2):
    bed = next(f for f in room2.furniture if f.name == "bed").polygon.mean(axis=0)
    times, _ = reach.lookup(np.array([bed, [1.0, 1.0], [20.0, 20.0]]))
    assert np.all(np.isinf(times))


def test_feasibility(reach):
    target = np.array([4.9, 3.5])
    time, _ = reach.lookup(target[None])
    assert np.isfinite(time[0])
    assert reach.feasible([[*target, time[0] + 0.1]])[0]
    assert not reach.feasible([[*target, time[0] - 0.1]])[0]


def test_free_nodes_keep_the_whole_footprint_clear(space):
    """Sampled free nodes: every point of the robot's and walker's boxes is off the furniture (dense check)."""
    rng = np.random.default_rng(0)
    nodes = rng.choice(np.flatnonzero(space.free.ravel()), 200, replace=False)
    poses = space.base_poses(nodes)
    u, v = np.meshgrid(np.linspace(-1, 1, 15), np.linspace(-1, 1, 15))
    for cx, cy, hx, hy in FOOTPRINT_BOXES:
        local = np.column_stack([cx + hx * u.ravel(), cy + hy * v.ravel()])
        for x, y, theta in poses:
            c, s = np.cos(theta), np.sin(theta)
            world = local @ np.array([[c, s], [-s, c]]) + [x, y]
            assert space.geometry.min_signed_distance(world).min() > 0


def test_path_to_starts_at_the_robot_and_ends_with_the_walker_at_the_target(reach):
    target = np.array([4.9, 3.5])
    path = reach.path_to(target)
    np.testing.assert_allclose(path[0], reach.start_pose)
    walker_end = path[-1, :2] + WALKER_OFFSET_M * np.array([np.cos(path[-1, 2]), np.sin(path[-1, 2])])
    assert np.linalg.norm(walker_end - target) <= reach.space.resolution
    assert np.all(np.abs(np.diff(path[1:, 2])) < 0.3)  # headings are unwrapped, one step at a time


def test_path_to_leaves_out_the_edges_a_check_refuses(reach, space):
    """A path asked with ``clear_edges`` uses none of the edges it refused, and still reaches the target."""
    target = np.array([4.9, 3.5])
    asked = []

    def clear_edges(nodes_a, nodes_b):
        # Refuse the shortest path's edges, every other third of them: the path must go around those.
        edges = list(zip(np.asarray(nodes_a).tolist(), np.asarray(nodes_b).tolist(), strict=True))
        if not asked:
            refused.update(edges[::3])
        asked.append(edges)
        return np.array([e not in refused and e[::-1] not in refused for e in edges])

    refused = set()
    path = reach.path_to(target, clear_edges=clear_edges)
    assert len(asked) >= 2 and refused
    assert not refused & set(asked[-1])
    np.testing.assert_allclose(path[1:, :2], space.base_poses([a for a, _ in asked[-1]] + [asked[-1][-1][1]])[:, :2])
    np.testing.assert_allclose(path[0], reach.start_pose)
    walker_end = path[-1, :2] + WALKER_OFFSET_M * np.array([np.cos(path[-1, 2]), np.sin(path[-1, 2])])
    assert np.linalg.norm(walker_end - target) <= space.resolution


def test_path_to_falls_back_to_the_shortest_path_when_no_edge_is_clear(reach):
    target = np.array([4.9, 3.5])
    path = reach.path_to(target, clear_edges=lambda a, b: np.zeros(len(a), dtype=bool))
    np.testing.assert_array_equal(path, reach.path_to(target))


@pytest.mark.parametrize("pose", [(5.56, 5.11, 0.0), (np.nan, 3.0, 0.0), (6.1, 2.9)])
def test_bad_start_is_an_error(room2, space, pose):
    with pytest.raises(ConfigError, match="robot's start"):
        RobotReach(room2, pose, space=space)


def test_every_reachable_point_is_on_free_floor(reach, room2):
    """The planners rely on it: a finite arrival time implies the point is off the furniture and on the floor."""
    rng = np.random.default_rng(3)
    lower, upper = room2.bounds
    points = rng.uniform(lower, upper, (20_000, 2))
    reachable = np.isfinite(reach.lookup(points)[0])
    assert reachable.sum() > 500
    assert reach.space.geometry.in_free_space(points[reachable], 0.1).all()


@pytest.mark.parametrize("room_name", ["room2", "outboard"])
def test_free_nodes_equal_the_test_of_every_footprint_point(room_name):
    from fallplan import room_path
    from fallplan.robot.reach import footprint_points
    from fallplan.room import load_room

    geometry = RoomGeometry(load_room(room_path(room_name)))
    space = ConfigurationSpace(geometry, resolution=0.1, headings=8)
    body = footprint_points() - [WALKER_OFFSET_M, 0.0]
    for k, theta in enumerate(space.headings):
        c, s = np.cos(theta), np.sin(theta)
        points = (space.cells[:, None, :] + (body @ np.array([[c, s], [-s, c]]))[None]).reshape(-1, 2)
        expected = geometry.in_free_space(points, space.margin).reshape(len(space.cells), -1).all(axis=1)
        np.testing.assert_array_equal(space.free[:, k], expected)
    assert space.free.any()


def test_reach_from_a_pose_is_computed_once_and_equals_a_fresh_field(room2, space):
    pose, other = (6.1, 2.9, np.pi / 2), (5.0, 3.4, 0.0)
    first = space.reach_from(pose)
    assert space.reach_from(np.array(pose)) is first
    assert space.reach_from(other) is not first
    fresh = RobotReach(room2, pose, space=space)
    np.testing.assert_array_equal(first.arrival_time, fresh.arrival_time)
    np.testing.assert_array_equal(first.path_length, fresh.path_length)


def test_the_two_way_graph_searches_like_the_undirected_one():
    """Same distances and the same predecessors (ties included) as an undirected search of the one-way graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from fallplan.robot.reach import _both_ways

    rng = np.random.default_rng(3)
    size = 60
    rows, cols = rng.integers(0, size, 400), rng.integers(0, size, 400)
    keep = rows < cols  # one way only, as the lattice stores its edges
    one_way = coo_matrix((rng.integers(1, 3, keep.sum()).astype(float), (rows[keep], cols[keep])), (size, size)).tocsr()
    two_way = _both_ways(one_way)
    for start in range(0, size, 7):
        expected = dijkstra(one_way, directed=False, indices=start, return_predecessors=True)
        found = dijkstra(two_way, directed=True, indices=start, return_predecessors=True)
        assert np.array_equal(expected[0], found[0]) and np.array_equal(expected[1], found[1])
