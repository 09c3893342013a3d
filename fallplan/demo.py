"""The README's main job: the whole pipeline on the bundled room, small enough to run in minutes.

On room2: generate a small Bed_R dataset (unaided and aided), train the motion models, run one
Bed_R scenario for each method on the same patient, and write ``replay.html`` (the mean + CVaR
scenario in Meshcat), ``riskmap.png``, ``fall_distribution.png`` and ``summary.md``. The dataset,
the models and finished scenarios are cached under the output folder for a second run.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from fallplan.fallrisk import FallRiskModel
from fallplan.paths import room_path
from fallplan.room.spec import load_room
from fallplan.sim.experiment import (
    DatasetConfig,
    ExperimentConfig,
    ModelsConfig,
    ScenarioSettings,
    run_experiment,
    scenario_dir,
)
from fallplan.sim.scenario import ScenarioResult

DEMO_START = "Bed_R"
DEMO_METHODS = ("none", "deterministic", "expected", "cvar", "mean_cvar")


def demo_config(out: Path) -> ExperimentConfig:
    return ExperimentConfig(
        room_file=room_path("room2"),
        dataset=DatasetConfig(out / "dataset", pairs="Bed_R:Toilet,Bed_R:Main Door", per_pair=8, mode="both", seed=0),
        models=ModelsConfig(out / "models", max_points=400, seed=0),
        starts=(DEMO_START,),
        scenarios=1,
        methods=DEMO_METHODS,
        seed=1,
        scenario=ScenarioSettings(cem="robust"),
    )


def run_demo(out: str | Path, workers: int = 2, progress: bool = True, say=print) -> dict:
    """Run the demo into ``out``; returns the paths it wrote."""
    from fallplan.viz.figures import experiment_figures
    from fallplan.viz.meshcat import (
        RoomView,
        record_scenario,
        start_meshcat,
        write_replay_html,
    )
    from fallplan.viz.riskmap import plot_risk_map

    out = Path(out)
    began = time.perf_counter()
    room = load_room(room_path("room2"))
    fall_model = FallRiskModel(room)
    plot_risk_map(FallRiskModel(room, resolution=0.05), out / "riskmap.png", title="room2: baseline fall score")
    config = demo_config(out)
    say(f"1/3 dataset and models for {DEMO_START} in {out} (cached), then one scenario per method")
    timings = run_experiment(config, out / "experiment", workers=workers, progress=progress)
    figures = experiment_figures(out / "experiment")
    shutil.copyfile(out / "experiment" / "figures" / f"distribution_{DEMO_START}.png", out / "fall_distribution.png")
    shutil.copyfile(out / "experiment" / "summary.md", out / "summary.md")
    say("2/3 replay of the mean + CVaR scenario")
    result = ScenarioResult.load(scenario_dir(out / "experiment", DEMO_START, 0, "mean_cvar"))
    meshcat = start_meshcat()
    view = RoomView(meshcat, room, fall_model, top_view=True)
    record_scenario(view, result.arrays, [str(g) for g in result.arrays["goals"]])
    write_replay_html(meshcat, out / "replay.html")
    say(f"3/3 done in {time.perf_counter() - began:.0f} s")
    return {
        "timings": timings,
        "files": [out / n for n in ("replay.html", "riskmap.png", "fall_distribution.png", "summary.md")],
        "figures": figures,
    }
