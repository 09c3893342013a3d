"""Live Meshcat for a closed loop running in a Diagram: the plant's bodies and the planner's drawings.

:func:`add_live_view` adds Drake's ``MeshcatVisualizer`` on the loop's SceneGraph (the room, the
robot and the walker it holds, as the follower moves them) and a :class:`PlannerOverlay` that
draws, every dt while the simulation runs, what :class:`fallplan.viz.meshcat.RoomView` draws in a
replay: the observed path, the predicted samples, the goals by intent, the intervention and the
robot's plan, and the patient. With ``visualizer.StartRecording()`` before and
``visualizer.PublishRecording()`` after ``Simulator.AdvanceTo``, the same run becomes a replay
(``write_replay_html``).
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.geometry import Cylinder, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from fallplan.viz.meshcat import RoomView, samples_by_goal

PATIENT = Rgba(0.2, 0.4, 0.9, 1.0)


class PlannerOverlay(LeafSystem):
    """Draws the planner's ``decision`` every dt and the patient's position every ``patient_period``.

    Each replan gets its own Meshcat folder (``live/frames/<r>``), shown from its time on, so a
    recording of the run replays every frame (recordings cannot create objects).
    """

    def __init__(self, view: RoomView, dt: float, patient_period: float = 0.05):
        super().__init__()
        self.view, self.meshcat = view, view.meshcat
        self._decision = self.DeclareAbstractInputPort("decision", AbstractValue.Make(None))
        self._patient = self.DeclareVectorInputPort("patient_position", 2)
        self.DeclarePeriodicPublishEvent(dt, 0.0, self._DrawDecision)
        self.DeclarePeriodicPublishEvent(patient_period, 0.0, self._DrawPatient)
        self.DeclareForcedPublishEvent(self._DrawDecision)
        self.meshcat.SetObject("live/patient", Cylinder(0.18, 1.7), PATIENT)
        self._drawn: list[float] = []  # replan times already drawn, frame r at index r

    def _DrawDecision(self, context) -> None:
        decision = self._decision.Eval(context)
        if decision is None or (self._drawn and decision.t <= self._drawn[-1]):
            return
        r, time_s = len(self._drawn), decision.t  # drawn at the next publish, recorded at its own time
        path = f"live/frames/{r}"
        predicted, weights = samples_by_goal(decision.predicted, decision.predicted_weight)
        self.view.draw_frame(
            path, decision.observed, predicted, weights, decision.intervention[:2], decision.plan_walker
        )
        self.meshcat.SetProperty(path, "visible", False, 0.0)  # hidden in a recording before its time
        self.meshcat.SetProperty(path, "visible", True, time_s)
        if r:
            self.meshcat.SetProperty(f"live/frames/{r - 1}", "visible", False, time_s)
        self.view.set_intent(dict(zip(decision.goals, decision.intent)), time_s)
        self._drawn.append(decision.t)

    def _DrawPatient(self, context) -> None:
        x, y = self._patient.Eval(context)
        self.meshcat.SetTransform("live/patient", RigidTransform([x, y, 0.85]), context.get_time())


def add_live_view(builder: DiagramBuilder, loop, meshcat: Meshcat, top_view: bool = False):
    """Add ``MeshcatVisualizer`` and a :class:`PlannerOverlay` for ``loop`` (from ``build_closed_loop``).

    Returns (visualizer, overlay).
    """
    view = RoomView(meshcat, loop.runner.room, loop.runner.fall_model, top_view=top_view, with_scene=False)
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, loop.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration, prefix="room")
    )
    overlay = builder.AddNamedSystem("planner_overlay", PlannerOverlay(view, loop.config.replan.dt))
    builder.Connect(loop.planner.GetOutputPort("decision"), overlay.GetInputPort("decision"))
    builder.Connect(loop.patient.GetOutputPort("position"), overlay.GetInputPort("patient_position"))
    return visualizer, overlay


def reset_overlay(overlay: PlannerOverlay) -> None:
    """Forget the frames drawn (before simulating again from a reset Context)."""
    overlay.meshcat.Delete("live/frames")
    overlay._drawn.clear()
