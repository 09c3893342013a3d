"""fallplan in your own Drake Diagram: a noisy observer of the patient sits between the patient and the planner."""

import numpy as np
from _common import ROOM, output_folder, small_dataset, small_models
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from fallplan.patient import PatientMotionGenerator
from fallplan.prediction import CachedField
from fallplan.prediction.training import load_models
from fallplan.robot import RobotMotionPlanner
from fallplan.room import load_room
from fallplan.room.geometry import RoomGeometry
from fallplan.sim.scenario import ScenarioConfig, ScenarioRunner
from fallplan.sim.systems import add_scenario_systems, simulate


class NoisyObserver(LeafSystem):
    """The user's perception: the patient's position plus Gaussian noise, redrawn at each dt step.

    The noise of step k is a function of (seed, k) alone, so a reset Simulator repeats the run.
    Positions that the noise would put off the floor are drawn again (a tracker reports the floor).
    """

    def __init__(self, geometry: RoomGeometry, sigma_m: float, dt: float, seed: int):
        super().__init__()
        self.geometry, self.sigma_m, self.dt, self.seed = geometry, sigma_m, dt, seed
        self.DeclareVectorInputPort("true_position", 2)
        self.DeclareVectorOutputPort("observed_position", 2, self._CalcObserved)

    def _CalcObserved(self, context, output):
        xy = self.get_input_port().Eval(context)
        step = int(np.floor(context.get_time() / self.dt + 1e-9))
        rng = np.random.default_rng([self.seed, step])
        for _ in range(100):
            noisy = xy + rng.normal(0.0, self.sigma_m, 2)
            if self.geometry.on_floor(noisy[None])[0]:
                break
        else:
            noisy = xy
        output.SetFromVector(noisy)


out = output_folder(__doc__)
room = load_room(ROOM)
_, models = load_models(small_models(out))
lower, upper = room.bounds
fields = {mode: CachedField(model, lower, upper, 0.05) for mode, model in models.items()}
runner = ScenarioRunner(room, small_dataset(out), fields, RobotMotionPlanner(room), PatientMotionGenerator(room))
config = ScenarioConfig("Bed_R", "mean_cvar", seed=0, cem="paper")

builder = DiagramBuilder()
loop = add_scenario_systems(builder, runner, config)  # patient, planner, robot in a plant, fall-risk monitor
observer = builder.AddNamedSystem("observer", NoisyObserver(RoomGeometry(room), 0.05, config.replan.dt, seed=7))
builder.Connect(loop.patient.GetOutputPort("position"), observer.get_input_port())
builder.Connect(observer.get_output_port(), loop.planner.GetInputPort("patient_position"))
observed_log = LogVectorOutput(observer.get_output_port(), builder, config.replan.dt)
observed_log.set_name("observed_position_log")
diagram = builder.Build()
diagram.set_name("my_station")
print("systems:", ", ".join(s.get_name() for s in diagram.GetSystems()))

simulator = Simulator(diagram)
noisy = simulate(loop, simulator)  # Simulator.AdvanceTo until the patient's path ends
noisy.save(out / "diagram")
clean = runner.run(config)  # the plain loop: the same patient, observed exactly

context = simulator.get_context()
steps = len(noisy.arrays["t"])  # the logs also hold the instant the simulation stopped
true_xy = loop.position_log.FindLog(context).data().T[:steps]
seen_xy = observed_log.FindLog(context).data().T[:steps]
error = np.linalg.norm(seen_xy - true_xy, axis=1)
print(f"observation error: mean {error.mean():.3f} m, max {error.max():.3f} m over {len(error)} steps")
for name, result in (("exact observations (loop)", clean), ("noisy observer (diagram)", noisy)):
    s = result.summary
    handoff = "no hand-off" if s["handoff"] is None else f"hand-off at {s['handoff']['time_s']:.1f} s"
    print(
        f"{name}: Bed_R -> {s['patient']['goal']}, {handoff}; fall score mean {s['scores']['mean']:.2f}, "
        f"CVaR 30 % {s['scores']['cvar_30']:.2f}, {s['replans']} replans"
    )
m = min(len(clean.arrays["intent"]), len(noisy.arrays["intent"]))
shift = np.abs(noisy.arrays["intent"][:m] - clean.arrays["intent"][:m]).max()
print(f"largest change of a goal's probability through the noise: {shift:.3f}")
print(f"wrote {out / 'diagram'}/scenario.npz and scenario.yaml")
