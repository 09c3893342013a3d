"""Meshcat views of a room and of what the planner sees (the paper's Fig. 3), live or recorded.

:class:`RoomView` draws, in Drake's Meshcat (bound to localhost, port 0 = any free port):

- the room, the robot and the walker from the MultibodyPlant (``MeshcatVisualizer``, illustration role),
- the baseline fall-risk map on the floor (a colour mesh),
- the goals as X markers, their opacity the intent probability,
- the observed path (solid), the predicted samples (opacity by their goal's probability),
- the intervention point (red), the robot's planned walker path (green),
- optionally a top view (``Set2dRenderMode``).

:func:`record_scenario` turns a saved closed-loop scenario into a Meshcat animation. Recordings
cannot create objects, so every frame's lines are created up front and shown only in their frame.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib import colormaps
from pydrake.geometry import (
    Box,
    Cylinder,
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from fallplan.fallrisk import FallRiskModel
from fallplan.io import atomic_path
from fallplan.room.scene import build_scene
from fallplan.room.spec import Room

OBSERVED = Rgba(0.1, 0.2, 0.8, 1.0)
PREDICTED = (0.55, 0.1, 0.75)
PLAN = Rgba(0.1, 0.7, 0.2, 1.0)
INTERVENTION = Rgba(0.9, 0.1, 0.1, 1.0)
GOAL = (0.15, 0.15, 0.15)
LINE_Z = 0.03


def start_meshcat(port: int = 0) -> Meshcat:
    """A Meshcat server on localhost (port 0: any free port); its URL is ``meshcat.web_url()``."""
    return Meshcat(MeshcatParams(host="localhost", port=port, show_stats_plot=False))


def _lift(xy: np.ndarray, z: float = LINE_Z) -> np.ndarray:
    """(3, N) points from (N, 2), at height z, for Meshcat's line calls."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.asfortranarray(np.vstack([xy.T, np.full(len(xy), z)]))


class RoomView:
    """A room in Meshcat with the robot and walker, the risk map and the planner's drawings.

    Parameters
    ----------
    meshcat : Meshcat
    room : Room
    fall_model : FallRiskModel, optional (built when not given)
    top_view : bool -- an orthographic view from above
    """

    def __init__(
        self,
        meshcat: Meshcat,
        room: Room,
        fall_model: FallRiskModel | None = None,
        top_view: bool = False,
        with_scene: bool = True,
    ):
        self.meshcat, self.room = meshcat, room
        self.fall_model = fall_model or FallRiskModel(room)
        if with_scene:  # else the caller's own diagram draws the room, the robot and the walker
            self._build_scene()
        self.goals = [p.name for p in room.places if p.goal is not None]
        self.goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
        self._draw_risk_map()
        self._draw_goals()
        lower, upper = room.bounds
        center = 0.5 * (lower + upper)
        if not top_view:
            meshcat.SetCameraPose([center[0] + 0.3, center[1] - 2.2, 6.5], [center[0], center[1], 0.0])
        else:
            margin = 0.3
            meshcat.Set2dRenderMode(
                RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [0, 0, 5]),
                lower[0] - margin,
                upper[0] + margin,
                lower[1] - margin,
                upper[1] + margin,
            )

    def _build_scene(self) -> None:
        builder = DiagramBuilder()
        self.scene = build_scene(self.room, with_robot=True, walker="welded", builder=builder)
        self.visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            self.scene.scene_graph,
            self.meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="room"),
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.scene.plant.GetMyMutableContextFromRoot(self.context)
        joints = [self.scene.plant.GetJointByName(n, self.scene.robot) for n in ("base_x", "base_y", "base_theta")]
        self._base_index = [j.position_start() for j in joints]

    def _draw_risk_map(self, resolution: float = 0.05) -> None:
        lower, upper = self.room.bounds
        xs = np.arange(lower[0], upper[0] + 1e-9, resolution)
        ys = np.arange(lower[1], upper[1] + 1e-9, resolution)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        points = np.column_stack([gx.ravel(), gy.ravel()])
        baseline = self.fall_model.baseline(points)
        shade = colormaps["RdYlGn_r"](np.clip((baseline - 0.4) / 1.1, 0, 1))[:, :3]
        shade[baseline <= 0] = 0.85  # off the floor
        nx, ny = gx.shape
        index = np.arange(nx * ny).reshape(nx, ny)
        a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
        faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])]).T.astype(np.int32)
        vertices = _lift(points, 0.002)
        self.meshcat.SetTriangleColorMesh("risk_map", vertices, np.asfortranarray(faces), np.asfortranarray(shade.T))

    def _draw_goals(self, size: float = 0.25) -> None:
        for goal in self.goals:
            x, y = self.goal_xy[goal]
            for k, angle in enumerate((np.pi / 4, -np.pi / 4)):
                path = f"goals/{goal}/bar{k}"
                self.meshcat.SetObject(path, Box(size, 0.04, 0.02), Rgba(*GOAL, 1.0))
                self.meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeZRotation(angle), [x, y, 0.02]))

    def set_robot(self, base_pose, time_s: float | None = None) -> None:
        """Move the robot (and the walker it holds) and publish; in a recording, at ``time_s``."""
        q = np.zeros(self.scene.plant.num_positions())
        q[self._base_index] = base_pose
        self.scene.plant.SetPositions(self.plant_context, q)
        if time_s is not None:
            self.context.SetTime(time_s)
        self.diagram.ForcedPublish(self.context)

    def set_intent(self, probabilities: dict, time_s: float | None = None) -> None:
        """Goal markers' opacity: 0.15 + 0.85 p(g)."""
        for goal in self.goals:
            opacity = 0.15 + 0.85 * float(probabilities.get(goal, 0.0))
            self._set(f"goals/{goal}", "modulated_opacity", opacity, time_s)

    def draw_frame(
        self, path: str, observed_xy, predicted=None, predicted_goal_weight=None, intervention_xy=None, plan_xy=None
    ) -> None:
        """Draw one planner state under ``path``: observed path, samples by goal, intervention, plan."""
        if len(observed_xy) >= 2:
            self.meshcat.SetLine(f"{path}/observed", _lift(observed_xy), 4.0, OBSERVED)
        for g, (samples, weight) in enumerate(zip(predicted or [], predicted_goal_weight or [])):
            if len(samples) == 0 or weight <= 0:
                continue
            start = np.hstack([_lift(s[:-1]) for s in samples])
            end = np.hstack([_lift(s[1:]) for s in samples])
            self.meshcat.SetLineSegments(
                f"{path}/predicted/{g}",
                np.asfortranarray(start),
                np.asfortranarray(end),
                1.5,
                Rgba(*PREDICTED, float(np.clip(0.1 + 0.9 * weight, 0.1, 1.0))),
            )
        if intervention_xy is not None and np.all(np.isfinite(intervention_xy)):
            self.meshcat.SetObject(f"{path}/intervention", Sphere(0.07), INTERVENTION)
            self.meshcat.SetTransform(f"{path}/intervention", RigidTransform([*intervention_xy, 0.07]))
        if plan_xy is not None and np.all(np.isfinite(plan_xy)):
            self.meshcat.SetLine(f"{path}/plan", _lift(plan_xy, LINE_Z + 0.01), 4.0, PLAN)

    def _set(self, path: str, name: str, value, time_s: float | None) -> None:
        if time_s is None:
            self.meshcat.SetProperty(path, name, value)
        else:
            self.meshcat.SetProperty(path, name, value, time_in_recording=time_s)


def _frame_contents(arrays: dict, r: int, goals: list[str]):
    """Observed path, predicted samples grouped by goal with the goal's weight, intervention and plan of replan r."""
    t = arrays["replan_t"][r]
    observed = arrays["xy"][arrays["t"] - arrays["t"][0] <= t + 1e-9]
    predicted, weights = samples_by_goal(arrays["predicted"][r], arrays["predicted_weight"][r])
    return observed, predicted, weights, arrays["intervention"][r, :2], arrays["plan_walker"][r]


def samples_by_goal(positions, sample_weight) -> tuple[list, list]:
    """Predicted samples (S, H+1, 2) grouped by goal, with each goal's total weight."""
    predicted, weights = [], []
    if positions is not None and positions.size:
        # Samples come in blocks per goal (K each); their weights are equal within a block.
        valid = sample_weight > 0
        keys = np.round(sample_weight[valid], 12)
        for value in np.unique(keys):
            rows = np.flatnonzero(valid)[keys == value]
            predicted.append(positions[rows].astype(float))
            weights.append(float(value * len(rows)))
    return predicted, weights


def record_scenario(view: RoomView, arrays: dict, goals: list[str], seconds_per_replan: float = 0.5) -> None:
    """Record a saved scenario as a Meshcat animation (one frame per replan), ready for ``StaticHtml``."""
    meshcat = view.meshcat
    replans = len(arrays["replan_t"])
    for r in range(replans):
        view.draw_frame(f"frames/{r}", *_frame_contents(arrays, r, goals))
        meshcat.SetProperty(f"frames/{r}", "visible", False)
    # The patient: a cylinder that walks the executed path.
    meshcat.SetObject("patient", Cylinder(0.18, 1.7), Rgba(0.2, 0.4, 0.9, 1.0))
    meshcat.StartRecording(frames_per_second=1.0 / seconds_per_replan, set_visualizations_while_recording=False)
    for r in range(replans):
        time_s = r * seconds_per_replan
        for other in range(replans):
            view._set(f"frames/{other}", "visible", other == r, time_s)
        view.set_intent(dict(zip(goals, arrays["intent"][r])), time_s)
        view.set_robot(arrays["robot_pose"][r], time_s)
        k = int(np.searchsorted(arrays["t"] - arrays["t"][0], arrays["replan_t"][r] - 1e-9))
        xy = arrays["xy"][min(k, len(arrays["xy"]) - 1)]
        meshcat.SetTransform("patient", RigidTransform([xy[0], xy[1], 0.85]), time_in_recording=time_s)
    meshcat.StopRecording()
    meshcat.PublishRecording()


def write_replay_html(meshcat: Meshcat, path: str | Path) -> Path:
    """Save the Meshcat scene (with its recording) as one self-contained HTML file."""
    path = Path(path)
    with atomic_path(path, suffix=".html") as temporary:
        temporary.write_text(meshcat.StaticHtml())
    return path
