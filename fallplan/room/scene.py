"""The Drake scene of a room: a MultibodyPlant and SceneGraph built from a :class:`Room`.

Every piece of furniture and every wall becomes one box welded to the world, with a collision
and an illustration geometry named after it; the floor is a thin box whose top is z = 0. The
mobile manipulator and the walker come from the SDF files in ``models/`` (package
``fallplan``); the walker is either a free body or welded to the robot's gripper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box, CollisionFilterDeclaration, Role, SceneGraph
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder

from fallplan.paths import models_dir
from fallplan.room import polygons
from fallplan.room.spec import Pose2, Room

ROBOT_URL = "package://fallplan/robot/mobile_manipulator.sdf"
WALKER_URL = "package://fallplan/walker/walker.sdf"
FLOOR_THICKNESS_M = 0.02

#: Illustration colours (RGBA) per furniture kind; walls and the floor have their own.
KIND_COLORS = {
    "bed": (0.55, 0.75, 0.95, 1.0),
    "toilet": (0.95, 0.95, 0.95, 1.0),
    "seated_bath": (0.85, 0.9, 0.95, 1.0),
    "sink": (0.8, 0.8, 0.85, 1.0),
    "chair": (0.55, 0.4, 0.25, 1.0),
    "cabinet": (0.65, 0.5, 0.35, 1.0),
    "grab_bar": (0.6, 0.6, 0.6, 1.0),
}
DEFAULT_FURNITURE_COLOR = (0.7, 0.6, 0.5, 1.0)
WALL_COLOR = (0.92, 0.9, 0.85, 1.0)
FLOOR_COLOR = (0.8, 0.8, 0.78, 1.0)


def configure_parser(parser: Parser) -> Parser:
    """Add the ``fallplan`` package (``models/``) to the parser's package map.

    Drake's ``drake_models`` package is removed: it downloads at run time, which cannot work
    here, so a stray ``package://drake_models/...`` fails at once instead of hanging.
    """
    package_map = parser.package_map()
    if package_map.Contains("drake_models"):
        package_map.Remove("drake_models")
    package_map.Add("fallplan", str(models_dir()))
    return parser


def _box_pose(center_xy, yaw: float, z_center: float) -> RigidTransform:
    return RigidTransform(RotationMatrix.MakeZRotation(yaw), [center_xy[0], center_xy[1], z_center])


def _register_box(plant: MultibodyPlant, name: str, pose: RigidTransform, size, color) -> None:
    shape = Box(*size)
    world = plant.world_body()
    plant.RegisterCollisionGeometry(world, pose, shape, name, CoulombFriction(0.8, 0.6))
    plant.RegisterVisualGeometry(world, pose, shape, name, np.asarray(color))


def add_room(plant: MultibodyPlant, room: Room) -> list[str]:
    """Weld the room's floor, furniture and walls to the world; returns the geometry names."""
    names = []
    lower, upper = room.bounds
    floor_center = 0.5 * (lower + upper)
    floor_size = (upper - lower) + 0.5
    _register_box(
        plant,
        "floor",
        _box_pose(floor_center, 0.0, -0.5 * FLOOR_THICKNESS_M),
        (floor_size[0], floor_size[1], FLOOR_THICKNESS_M),
        FLOOR_COLOR,
    )
    names.append("floor")
    for item in room.furniture:
        center, size, yaw = item.box
        color = KIND_COLORS.get(item.kind, DEFAULT_FURNITURE_COLOR)
        _register_box(
            plant, item.name, _box_pose(center, yaw, 0.5 * item.height), (size[0], size[1], item.height), color
        )
        names.append(item.name)
    for i, wall in enumerate(room.walls):
        center, size, yaw = polygons.rectangle_to_box(wall.polygon)
        _register_box(
            plant, f"wall_{i}", _box_pose(center, yaw, 0.5 * wall.height), (size[0], size[1], wall.height), WALL_COLOR
        )
        names.append(f"wall_{i}")
    return names


@dataclass
class RoomScene:
    """Handles to a built scene (before or after ``builder.Build()``)."""

    room: Room
    builder: DiagramBuilder
    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: ModelInstanceIndex | None
    walker: ModelInstanceIndex | None
    walker_welded: bool


def build_scene(
    room: Room,
    with_robot: bool = True,
    walker: str | None = "free",
    time_step: float = 0.0,
    builder: DiagramBuilder | None = None,
) -> RoomScene:
    """Build (and finalize) a plant with the room and, optionally, the robot and walker.

    Parameters
    ----------
    room : Room
    with_robot : bool
        Add the mobile manipulator (planar base joints x, y, theta and a two-joint arm).
    walker : {"free", "welded", None}
        Add the walker as a free body, welded to the robot's gripper, or not at all.
    time_step : float
        The plant's time step (0: continuous).
    builder : DiagramBuilder, optional
        Add to this builder (e.g. to connect a visualizer); a new one otherwise.

    Returns
    -------
    RoomScene
        The finalized plant is ready for queries; call ``scene.builder.Build()`` for a diagram.
    """
    if walker not in ("free", "welded", None):
        raise ValueError(f"walker must be 'free', 'welded' or None, got {walker!r}")
    if walker == "welded" and not with_robot:
        raise ValueError("a welded walker needs the robot")
    builder = builder or DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step)
    robot, walker_instance = populate_plant(plant, room, with_robot, walker)
    if with_robot:
        _filter_robot_self_collisions(plant, scene_graph, [m for m in (robot, walker_instance) if m is not None])
    return RoomScene(room, builder, plant, scene_graph, robot, walker_instance, walker == "welded")


def populate_plant(plant: MultibodyPlant, room: Room, with_robot: bool = True, walker: str | None = "free"):
    """Add the room, the robot and the walker (free, welded or None) to ``plant`` and finalize it.

    Returns the robot's and the walker's model instances (None when not added).
    """
    add_room(plant, room)
    parser = configure_parser(Parser(plant))
    robot = parser.AddModels(url=ROBOT_URL)[0] if with_robot else None
    walker_instance = parser.AddModels(url=WALKER_URL)[0] if walker else None
    if walker == "welded":
        plant.WeldFrames(
            plant.GetFrameByName("gripper", robot),
            plant.GetFrameByName("grasp", walker_instance),
            RigidTransform(RotationMatrix.MakeZRotation(np.pi), np.zeros(3)),
        )
    plant.Finalize()
    return robot, walker_instance


def _filter_robot_self_collisions(plant, scene_graph, instances) -> None:
    bodies = [plant.get_body(b) for m in instances for b in plant.GetBodyIndices(m)]
    geometry_set = plant.CollectRegisteredGeometries(bodies)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(geometry_set))


def set_robot_pose(scene: RoomScene, context, pose: Pose2, arm=(0.0, 0.0)) -> None:
    """Set the robot's base pose (x, y, heading) and arm joints in a plant context."""
    plant = scene.plant
    plant.GetJointByName("base_x", scene.robot).set_translation(context, pose.x)
    plant.GetJointByName("base_y", scene.robot).set_translation(context, pose.y)
    plant.GetJointByName("base_theta", scene.robot).set_angle(context, pose.heading)
    plant.GetJointByName("shoulder_yaw", scene.robot).set_angle(context, arm[0])
    plant.GetJointByName("shoulder_pitch", scene.robot).set_angle(context, arm[1])


def set_walker_pose(scene: RoomScene, context, pose: Pose2) -> None:
    """Place a free walker on the floor at (x, y) with the given heading."""
    if scene.walker_welded:
        raise ValueError("the walker is welded to the gripper; move the robot instead")
    body = scene.plant.GetBodyByName("walker", scene.walker)
    scene.plant.SetFreeBodyPose(context, body, RigidTransform(RollPitchYaw(0, 0, pose.heading), [pose.x, pose.y, 0.0]))


def proximity_geometry_names(scene: RoomScene) -> dict:
    """GeometryId -> name of every collision geometry in the scene."""
    inspector = scene.scene_graph.model_inspector()
    return {gid: inspector.GetName(gid) for gid in inspector.GetAllGeometryIds(Role.kProximity)}
