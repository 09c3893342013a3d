"""Closed loop: the robot watches a held-out patient, replans every 0.5 s, brings the walker; replay in Meshcat."""

from _common import ROOM, output_folder, small_dataset, small_models

from fallplan.patient import PatientMotionGenerator
from fallplan.prediction import CachedField
from fallplan.prediction.training import load_models
from fallplan.robot import RobotMotionPlanner
from fallplan.room import load_room
from fallplan.sim.scenario import ScenarioConfig, ScenarioRunner
from fallplan.viz.meshcat import (
    RoomView,
    record_scenario,
    start_meshcat,
    write_replay_html,
)

out = output_folder(__doc__)
room = load_room(ROOM)
_, models = load_models(small_models(out))
lower, upper = room.bounds
fields = {mode: CachedField(model, lower, upper, 0.05) for mode, model in models.items()}
runner = ScenarioRunner(room, small_dataset(out), fields, RobotMotionPlanner(room), PatientMotionGenerator(room))

result = runner.run(ScenarioConfig("Bed_R", "mean_cvar", seed=0, cem="paper"))
result.save(out / "scenario")
s = result.summary
print(f"patient Bed_R -> {s['patient']['goal']}; hand-off: {s['handoff']}; fall score mean {s['scores']['mean']:.2f}")

meshcat = start_meshcat()  # localhost, any free port
print(f"Meshcat at {meshcat.web_url()}")
record_scenario(RoomView(meshcat, room, top_view=True), result.arrays, [str(g) for g in result.arrays["goals"]])
write_replay_html(meshcat, out / "replay.html")
print(f"wrote {out / 'replay.html'} (open it in a browser)")
