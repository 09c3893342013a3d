"""The Drake scene built from a room: named boxes, the robot, the walker free or welded."""

import time

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from fallplan.room import polygons
from fallplan.room.scene import (
    build_scene,
    configure_parser,
    proximity_geometry_names,
    set_robot_pose,
    set_walker_pose,
)
from fallplan.room.spec import Pose2


def _contexts(scene):
    diagram = scene.builder.Build()
    context = diagram.CreateDefaultContext()
    return diagram, scene.plant.GetMyContextFromRoot(context), scene.scene_graph.GetMyContextFromRoot(context)


def test_one_named_box_per_object_and_wall(room2):
    scene = build_scene(room2, with_robot=False, walker=None)
    names = sorted(proximity_geometry_names(scene).values())
    expected = sorted([f.name for f in room2.furniture] + [f"wall_{i}" for i in range(len(room2.walls))] + ["floor"])
    assert names == expected
    inspector = scene.scene_graph.model_inspector()
    assert len(inspector.GetAllGeometryIds(Role.kIllustration)) == len(expected)


def test_boxes_follow_their_polygons(room2):
    scene = build_scene(room2, with_robot=False, walker=None)
    inspector = scene.scene_graph.model_inspector()
    by_name = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds(Role.kProximity)}
    for item in room2.furniture:
        gid = by_name[item.name]
        pose = inspector.GetPoseInFrame(gid)
        box = inspector.GetShape(gid)
        corners = polygons.box_corners(
            pose.translation()[:2], [box.width(), box.depth()], RollPitchYaw(pose.rotation()).yaw_angle()
        )
        distances = np.linalg.norm(corners[:, None] - item.polygon[None], axis=-1).min(axis=1)
        assert distances.max() < 1e-9
        assert box.height() == pytest.approx(item.height)
        assert pose.translation()[2] == pytest.approx(0.5 * item.height)


def test_robot_base_is_planar_with_the_footprint(room2):
    scene = build_scene(room2, walker=None)
    plant = scene.plant
    joints = {plant.get_joint(j).name(): plant.get_joint(j) for j in plant.GetJointIndices(scene.robot)}
    assert {"base_x", "base_y", "base_theta", "shoulder_yaw", "shoulder_pitch"} <= set(joints)
    assert plant.num_positions() == 5
    inspector = scene.scene_graph.model_inspector()
    base = plant.GetBodyByName("base_link", scene.robot)
    (gid,) = plant.GetCollisionGeometriesForBody(base)
    shape = inspector.GetShape(gid)
    assert (shape.width(), shape.depth()) == pytest.approx((0.58, 0.38))
    assert plant.HasFrameNamed("gripper", scene.robot)


def test_welded_walker_is_carried_in_front(room2):
    scene = build_scene(room2, walker="welded")
    _, plant_context, scene_graph_context = _contexts(scene)
    start = room2.robot_starts[0].robot
    set_robot_pose(scene, plant_context, start)
    walker = scene.plant.EvalBodyPoseInWorld(plant_context, scene.plant.GetBodyByName("walker", scene.walker))
    heading = np.array([np.cos(start.heading), np.sin(start.heading)])
    offset = walker.translation()[:2] - start.xy
    assert offset @ heading == pytest.approx(0.49, abs=1e-9)  # gripper 0.33 m + grasp bar 0.16 m
    assert abs(heading[0] * offset[1] - heading[1] * offset[0]) < 1e-9
    assert walker.translation()[2] == pytest.approx(0.0, abs=1e-12)
    assert scene.plant.num_positions() == 5  # the walker adds no degrees of freedom
    query = scene.scene_graph.get_query_output_port().Eval(scene_graph_context)
    assert query.ComputePointPairPenetration() == []  # the default start is clear of the room


def test_free_walker_can_be_placed(room2):
    scene = build_scene(room2, walker="free")
    _, plant_context, _ = _contexts(scene)
    set_walker_pose(scene, plant_context, Pose2(6.0, 2.8, 1.5708))
    pose = scene.plant.EvalBodyPoseInWorld(plant_context, scene.plant.GetBodyByName("walker", scene.walker))
    np.testing.assert_allclose(pose.translation(), [6.0, 2.8, 0.0])
    assert scene.plant.num_positions() == 5 + 7


def test_scene_for_the_outboard_room(room_outboard):
    scene = build_scene(room_outboard, walker="welded")
    assert (
        len(proximity_geometry_names(scene)) == len(room_outboard.furniture) + len(room_outboard.walls) + 1 + 2
    )  # floor, robot base, walker


def test_bad_scene_options(room2):
    with pytest.raises(ValueError, match="walker"):
        build_scene(room2, walker="carried")
    with pytest.raises(ValueError, match="needs the robot"):
        build_scene(room2, with_robot=False, walker="welded")


def test_stray_drake_models_urls_fail_at_once():
    parser = configure_parser(Parser(MultibodyPlant(0.0)))
    start = time.monotonic()
    with pytest.raises(Exception, match="drake_models"):
        parser.AddModels(url="package://drake_models/iiwa_description/sdf/iiwa14_no_collision.sdf")
    assert time.monotonic() - start < 5.0
