"""The analytic 2-D signed distance against SceneGraph, and its AutoDiff gradient."""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from fallplan.room import RoomGeometry
from fallplan.room.scene import build_scene, proximity_geometry_names

QUERY_HEIGHT_M = 0.2


def _scenegraph_distances(room, points):
    scene = build_scene(room, with_robot=False, walker=None)
    diagram = scene.builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene.scene_graph.get_query_output_port().Eval(scene.scene_graph.GetMyContextFromRoot(context))
    names = proximity_geometry_names(scene)
    per_point = []
    for x, y in points:
        results = query.ComputeSignedDistanceToPoint([x, y, QUERY_HEIGHT_M], 100.0)
        per_point.append({names[r.id_G]: r.distance for r in results})
    return per_point


def _expected_3d(distance_2d, height):
    """A box's 3-D signed distance at z = QUERY_HEIGHT_M when its footprint distance is known."""
    below_top = height - QUERY_HEIGHT_M
    return np.where(distance_2d > 0, distance_2d, np.maximum(distance_2d, -min(QUERY_HEIGHT_M, below_top)))


@pytest.mark.parametrize("room_name", ["room2", "room_outboard"])
def test_signed_distance_matches_scenegraph(room_name, request):
    room = request.getfixturevalue(room_name)
    geometry = RoomGeometry(room)
    lower, upper = room.bounds
    rng = np.random.default_rng(7)
    points = rng.uniform(lower - 0.3, upper + 0.3, size=(1000, 2))
    distance_2d, _ = geometry.signed_distances(points)
    heights = [f.height for f in room.furniture] + [w.height for w in room.walls]
    scenegraph = _scenegraph_distances(room, points)
    worst = 0.0
    for k, name in enumerate(geometry.obstacles.names):
        expected = _expected_3d(distance_2d[:, k], heights[k])
        actual = np.array([d[name] for d in scenegraph])
        worst = max(worst, np.max(np.abs(actual - expected)))
    assert worst <= 1e-9
    inside = (distance_2d < 0).any(axis=1)
    assert 0 < inside.sum() < len(points)  # the sample covers both sides of the boundaries


def test_gradient_matches_finite_differences(room2):
    geometry = RoomGeometry(room2)
    rng = np.random.default_rng(3)
    points = rng.uniform([3.5, 2.0], [6.3, 6.5], size=(300, 2))
    _, gradient = geometry.signed_distances(points)
    h = 1e-7
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = h
        plus, _ = geometry.signed_distances(points + step)
        minus, _ = geometry.signed_distances(points - step)
        numeric = (plus - minus) / (2 * h)
        smooth = np.abs(numeric - gradient[..., axis]) < 1e-4
        assert smooth.mean() > 0.99  # kinks (medial axes, corners) are measure zero


def test_autodiff_min_distance(room2):
    geometry = RoomGeometry(room2)
    points = np.array([[4.75, 2.7], [5.5, 4.5], [3.6, 4.5], [5.9, 6.0]])
    flat = points.ravel()
    ad = InitializeAutoDiff(flat).reshape(-1)
    result = geometry.min_signed_distance(ad.reshape(-1, 2))
    values = ExtractValue(result).ravel()
    np.testing.assert_allclose(values, geometry.min_signed_distance(points), atol=1e-15)
    jacobian = ExtractGradient(result)
    _, gradient = geometry.signed_distances(points)
    distance, _ = geometry.signed_distances(points)
    nearest = distance.argmin(axis=1)
    for k in range(len(points)):
        expected = np.zeros(len(flat))
        expected[2 * k : 2 * k + 2] = gradient[k, nearest[k]]
        np.testing.assert_allclose(jacobian[k], expected, atol=1e-12)


def test_free_space_queries(room2):
    geometry = RoomGeometry(room2)
    bed = next(f for f in room2.furniture if f.name == "bed")
    center = bed.polygon.mean(axis=0)
    assert not geometry.in_free_space(center[None])[0]
    assert geometry.in_free_space(np.array([[5.5, 4.2]]), clearance=0.1)[0]
    assert not geometry.on_floor(np.array([[1.0, 1.0]]))[0]


def test_clearance_constraint_in_a_mathematical_program(room2):
    """The signed distance works as a MathematicalProgram constraint (AutoDiff through SNOPT)."""
    from pydrake.solvers import MathematicalProgram, SnoptSolver

    geometry = RoomGeometry(room2)
    bed_center = next(f for f in room2.furniture if f.name == "bed").polygon.mean(axis=0)
    program = MathematicalProgram()
    point = program.NewContinuousVariables(2, "point")
    program.AddQuadraticErrorCost(np.eye(2), bed_center, point)
    clearance = 0.1
    constraint = program.AddConstraint(
        lambda p: geometry.min_signed_distance(p.reshape(1, 2)), [clearance], [np.inf], point
    )
    constraint.evaluator().set_description("clearance")
    program.SetInitialGuess(point, [5.5, 4.2])
    result = SnoptSolver().Solve(program)
    assert result.is_success(), result.GetInfeasibleConstraintNames(program)
    solution = result.GetSolution(point)
    assert geometry.min_signed_distance(solution[None])[0] == pytest.approx(clearance, abs=1e-6)


def _inside_by_winding(polygon, point):
    """Reference: strictly inside by the winding number, boundary points (within 1e-12) excluded."""
    winding = 0
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        edge, relative = b - a, point - a
        t = np.clip(relative @ edge / (edge @ edge), 0.0, 1.0)
        if np.linalg.norm(relative - t * edge) <= 1e-12:
            return False
        cross = edge[0] * relative[1] - edge[1] * relative[0]
        if a[1] <= point[1] < b[1] and cross > 0:
            winding += 1
        elif b[1] <= point[1] < a[1] and cross < 0:
            winding -= 1
    return winding != 0


def test_polygon_containment_is_strict_and_handles_concave_polygons():
    from fallplan.room import polygons

    l_shape = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])
    grid = np.stack(np.meshgrid(np.linspace(-0.5, 2.5, 31), np.linspace(-0.5, 2.5, 31)), -1).reshape(-1, 2)
    rng = np.random.default_rng(5)
    points = np.vstack([grid, rng.uniform(-0.5, 2.5, (500, 2)), l_shape, [[1.5, 1.0 + 1e-13], [1.0 - 1e-9, 1.5]]])
    expected = np.array([_inside_by_winding(l_shape, p) for p in points])
    np.testing.assert_array_equal(polygons.contains(l_shape, points), expected)
    assert not polygons.contains(l_shape, [[1.5, 1.5]])[0]  # the notch
    assert polygons.contains(l_shape, [[0.5, 1.5]])[0]


def test_distances_without_the_gradient_equal_signed_distances(room2):
    geometry = RoomGeometry(room2)
    lower, upper = room2.bounds
    points = np.random.default_rng(11).uniform(lower - 0.3, upper + 0.3, size=(2000, 2))
    distance, _ = geometry.signed_distances(points)
    fast = geometry.obstacles.distances(points)
    np.testing.assert_allclose(fast, distance, rtol=0, atol=1e-12)
    assert (fast < 0).any() and (fast > 0).any()
    np.testing.assert_array_equal(geometry.obstacles.subset([2]).distances(points)[:, 0], fast[:, 2])
