"""The ``fallplan`` command. Each sub-command is a thin layer over the library.

Errors a user can cause print one line ``error: ...`` on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from fallplan.errors import ConfigError, FallplanError, one_line

EXIT_USAGE = 2
EXIT_BROKEN_PIPE = 141  # as a shell reports a process ended by SIGPIPE


class _Parser(argparse.ArgumentParser):
    """Usage errors as one ``error:`` line naming the command and option, exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"error: {self.prog}: {one_line(message)} (see {self.prog} --help)\n")


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _fraction(text: str) -> float:
    value = _number(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text!r}")
    return value


def _whole(text: str, least: int, most: int | None = None) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < least or (most is not None and value > most):
        bound = f">= {least}" if most is None else f"in {least}..{most}"
        raise argparse.ArgumentTypeError(f"must be {bound}, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    return _whole(text, 1)


def _seed(text: str) -> int:
    return _whole(text, 0)


def _port(text: str) -> int:
    return _whole(text, 0, 65535)


def _cmd_room_check(args) -> int:
    from fallplan.room import load_room
    from fallplan.room.checks import check_room

    room = load_room(args.room)
    report = check_room(room)
    report.raise_first()
    lower, upper = room.bounds
    print(f"room {room.name!r} ({args.room}) is valid and passes the pipeline checks ({len(report.warnings)} warnings)")
    print(f"  areas: {', '.join(f'{a.name} (floor {a.floor_risk:g})' for a in room.areas)}")
    print(f"  extent: x {lower[0]:.2f}..{upper[0]:.2f} m, y {lower[1]:.2f}..{upper[1]:.2f} m")
    print(
        f"  furniture: {len(room.furniture)}; walls: {len(room.walls)}; doors: {len(room.doors)}; "
        f"lights: {len(room.lights)}"
    )
    print(f"  places: {', '.join(p.name for p in room.places)}")
    for start, goals in room.goal_sets.items():
        print(f"  goals from {start}: {', '.join(f'{g} {p:.2f}' for g, p in goals.items())}")
    origin, size = room.fall_map.origin, room.fall_map.size
    print(f"  fall map: origin ({origin[0]:g}, {origin[1]:g}) m, size {size[0]:g} x {size[1]:g} m")
    print(f"  sha256: {room.sha256}")
    for warning in report.warnings:
        print(f"warning: {one_line(f'{warning.field}: {warning.message}')}")
    return 0


def _cmd_room_import_herd(args) -> int:
    from fallplan.room.herd import import_herd, write_room_yaml

    result = import_herd(args.day, args.night)
    write_room_yaml(result, args.out)
    counts = result.counts
    print(
        f"wrote {args.out}: {counts['furniture']} furniture, {counts['doors']} doors, {counts['lights']} lights, "
        f"{counts['walls']} walls; defaults: {counts['places']} places, {len(result.data['goal_sets'])} goal sets, "
        "1 robot start"
    )
    for note in result.notes:
        print(f"note: {note}")
    if result.night_lights is not None:
        night_out = Path(args.out).with_name(Path(args.out).stem + "_night" + Path(args.out).suffix)
        night_name = Path(args.night).name
        write_room_yaml(result, night_out, lights=result.night_lights, note=f"lights at night, read from {night_name}")
        print(f"wrote {night_out}: the same room with the {len(result.night_lights)} night lights")
    print(f"check it with: fallplan room check {args.out}")
    return 0


def _cmd_riskmap(args) -> int:
    from fallplan.fallrisk import FallRiskModel
    from fallplan.io import write_grid_csv
    from fallplan.room import load_room

    room = load_room(args.room)
    model = FallRiskModel(room, resolution=args.resolution)
    write_grid_csv(args.out, model.baseline_grid())
    print(f"wrote {args.out} ({model.grid.shape[0]} x {model.grid.shape[1]} cells at {args.resolution:g} m)")
    if args.png:
        from fallplan.viz.riskmap import plot_risk_map

        plot_risk_map(model, args.png)
        print(f"wrote {args.png}")
    return 0


def _cmd_demo(args) -> int:
    from fallplan.demo import run_demo

    outcome = run_demo(args.out, workers=args.workers, progress=not args.no_progress)
    print(Path(args.out, "summary.md").read_text())
    print("wrote " + ", ".join(str(p) for p in outcome["files"]))
    print(f"open {Path(args.out, 'replay.html')} in a browser to replay the mean + CVaR scenario")
    return 0


def _recorded_scenario(args, port: int = 0):
    """A Meshcat server holding the scenario folder ``args.scenario`` as a recording."""
    from fallplan.room.spec import load_room
    from fallplan.sim.scenario import ScenarioResult
    from fallplan.viz.meshcat import RoomView, record_scenario, start_meshcat

    result = ScenarioResult.load(args.scenario)
    room = load_room(args.room) if args.room else _room_of(result)
    meshcat = start_meshcat(port)
    record_scenario(RoomView(meshcat, room, top_view=args.top), result.arrays, [str(g) for g in result.arrays["goals"]])
    return meshcat


def _cmd_replay(args) -> int:
    from fallplan.viz.meshcat import write_replay_html

    write_replay_html(_recorded_scenario(args), args.html)
    print(f"wrote {args.html}")
    return 0


def _cmd_view(args) -> int:
    import signal
    import threading

    meshcat = _recorded_scenario(args, args.port)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    print(f"Meshcat: {meshcat.web_url()} (the scenario plays as an animation; Ctrl-C to stop)", flush=True)
    while not stop.wait(0.5):
        pass
    print("stopped", flush=True)
    return 0


def _room_of(result):
    from fallplan import room_path
    from fallplan.room.spec import load_room

    try:
        room = load_room(room_path(result.summary["room"]))
    except FileNotFoundError as missing:
        raise ConfigError(f"{missing}; pass --room") from None
    if room.sha256 != result.summary.get("room_sha256"):
        raise ConfigError(
            f"the scenario was run in another room than the bundled {result.summary['room']}; pass --room"
        )
    return room


def _cmd_generate(args) -> int:
    from fallplan.patient.config import GeneratorConfig
    from fallplan.patient.generate import generate_dataset

    config = (
        GeneratorConfig.from_dict(_read_yaml_mapping(args.config, "--config")) if args.config else GeneratorConfig()
    )
    if args.solver:
        from dataclasses import replace

        config = replace(config, solver=args.solver)
    manifest = generate_dataset(
        args.room,
        args.out,
        pairs=args.pairs,
        per_pair=args.per_pair,
        mode=args.mode,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        config=config,
        test_fraction=args.test_fraction,
        progress=not args.no_progress,
    )
    counts = manifest["counts"]
    print(
        f"{counts['solved']} of {counts['requested']} trajectories solved ({counts['failed']} failed), "
        f"{manifest['split']['train']} train / {manifest['split']['test']} test"
    )
    print(f"wrote {Path(args.out) / 'trajectories.npz'} and {Path(args.out) / 'manifest.yaml'}")
    return 0


def _cmd_export_csv(args) -> int:
    from fallplan.patient.dataset import load_dataset
    from fallplan.patient.export import export_csv

    rows = export_csv(load_dataset(args.dataset), args.out, fmt=args.format, split=args.split)
    print(f"wrote {rows} rows to {args.out}")
    return 0


def _cmd_train(args) -> int:
    from fallplan.patient.dataset import load_dataset
    from fallplan.room import load_room
    from fallplan.sim.experiment import ModelsConfig, train_room_models

    dataset = load_dataset(args.dataset)
    room = load_room(args.room or dataset.manifest["room_file"])
    if room.sha256 != dataset.manifest.get("room_sha256"):
        raise ConfigError(f"{room.source}: not the room the dataset {args.dataset} was generated in (SHA-256 differs)")
    settings = ModelsConfig(Path(args.out), args.max_points, args.prior_mean, args.seed, args.validation_fraction)
    description = train_room_models(dataset, room, settings)
    for mode, goals in description["modes"].items():
        print(f"{mode}: one GP pair per goal for {', '.join(goals)}")
    print(f"wrote {args.out}")
    return 0


def _cmd_evaluate_prediction(args) -> int:
    from fallplan.errors import ConfigError
    from fallplan.io import atomic_path
    from fallplan.patient.dataset import load_dataset
    from fallplan.prediction.evaluation import (
        COLUMNS,
        LEAD_STEPS,
        constant_velocity_noise,
        evaluate,
    )
    from fallplan.prediction.field import CachedField
    from fallplan.prediction.sampler import ActivityTimeline
    from fallplan.prediction.training import load_models
    from fallplan.room import load_room

    description, models = load_models(args.models)
    dataset = load_dataset(args.dataset)
    if description.get("room_sha256") != dataset.manifest.get("room_sha256"):
        raise ConfigError(f"{args.models}: the models were trained in another room than the dataset {args.dataset}")
    if "unaided" not in models:
        raise ConfigError(f"{args.models}: no unaided motion model to evaluate")
    room = load_room(args.room or dataset.manifest["room_file"])
    lower, upper = room.bounds
    field = CachedField(models["unaided"], lower, upper, resolution=args.field_resolution)
    goal_positions = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
    # The baseline's noise comes from the models' own training walks (the evaluated dataset may be
    # of another walking style); from this dataset's training split when those are not at hand.
    training = dataset
    if (
        Path(str(description.get("dataset", ""))).is_dir()
        and Path(description["dataset"]).resolve() != dataset.path.resolve()
    ):
        training = load_dataset(description["dataset"])
    training_walks = training.trajectories(split="train", aided=False)
    cv_variance = constant_velocity_noise(training_walks)
    cv_variance_lead = constant_velocity_noise(training_walks, LEAD_STEPS)
    split = None if args.split == "all" else args.split
    rows = evaluate(
        field,
        dataset.trajectories(split=split, aided=False),
        room.goal_sets,
        goal_positions,
        cv_variance,
        free_space=room,
        cv_variance_lead=cv_variance_lead,
        activities=ActivityTimeline.from_generator(dataset.manifest["generator"], room),
        goal_jitter=float(dataset.manifest["generator"].get("jitter", 0.0)),
    )
    header = " ".join(f"{c:>14}" for c in COLUMNS)
    print(header)
    for row in rows:
        print(" ".join(f"{row[c]:>14.3f}" if isinstance(row[c], float) else f"{row[c]:>14}" for c in COLUMNS))
    with atomic_path(args.out) as temporary, open(temporary, "w") as handle:
        handle.write(",".join(COLUMNS) + "\n")
        for row in rows:
            handle.write(
                ",".join(f"{row[c]:.6f}" if isinstance(row[c], float) else str(row[c]) for c in COLUMNS) + "\n"
            )
    print(f"wrote {args.out}")
    return 0


def _read_yaml_mapping(path: str, option: str) -> dict:
    from fallplan.io import read_yaml

    return read_yaml(path, f"{option} (a YAML mapping)")


def _cmd_simulate(args) -> int:
    from fallplan.patient.dataset import load_dataset
    from fallplan.room.spec import load_room
    from fallplan.sim.experiment import check_models_room, make_runner
    from fallplan.sim.scenario import ScenarioConfig

    room = load_room(args.room)
    description = check_models_room(args.models, room)
    dataset_dir = args.dataset or description["dataset"]
    config = ScenarioConfig(args.start, args.method, seed=args.seed, robot_start=args.robot_start, cem=args.cem)
    if load_dataset(dataset_dir).manifest.get("room_sha256") != room.sha256:
        raise ConfigError(f"{dataset_dir}: the dataset was generated for another room than {args.room}")
    runner = make_runner(str(args.room), str(dataset_dir), str(args.models))
    if args.engine == "drake":
        result = _simulate_in_diagram(runner, config, args)
    else:
        if args.live or args.html:
            raise ConfigError("simulate: --live and --html need --engine drake (use fallplan replay for a loop run)")
        result = runner.run(config)
    result.save(args.out)
    s = result.summary
    handoff = "no hand-off" if s["handoff"] is None else f"hand-off at {s['handoff']['time_s']:.1f} s"
    print(
        f"{args.start} -> {s['patient']['goal']}, {args.method}: {handoff}; fall score mean {s['scores']['mean']:.2f}, "
        f"CVaR 30 % {s['scores']['cvar_30']:.2f}; wrote {args.out}/scenario.npz and scenario.yaml"
    )
    return 0


def _simulate_in_diagram(runner, config, args):
    """The scenario through a Diagram and Simulator; with --live or --html, in Meshcat as it runs."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from fallplan.sim.systems import build_closed_loop, simulate

    builder = DiagramBuilder()
    loop = build_closed_loop(builder, runner, config)
    visualizer = meshcat = None
    if args.live or args.html:
        from fallplan.viz.live import add_live_view
        from fallplan.viz.meshcat import start_meshcat

        meshcat = start_meshcat()
        visualizer, _ = add_live_view(builder, loop, meshcat, top_view=args.top)
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(args.realtime_rate if args.live else 0.0)
    if visualizer is not None:
        visualizer.StartRecording()
    result = simulate(loop, simulator)
    if visualizer is not None:
        diagram.ForcedPublish(simulator.get_context())
        visualizer.PublishRecording()
    if args.html:
        from fallplan.viz.meshcat import write_replay_html

        write_replay_html(meshcat, args.html)
        print(f"wrote {args.html}")
    return result


def _cmd_experiment(args) -> int:
    from fallplan.sim.experiment import load_experiment, run_experiment
    from fallplan.sim.study import is_study, load_study, run_study

    options = {"workers": args.workers, "scheduler": args.scheduler, "progress": not args.no_progress}
    if is_study(args.config):
        study = load_study(args.config)
        began = time.perf_counter()
        timings = run_study(study, args.out, scenarios=args.scenarios, **options)
        for entry in study.rooms:
            print(f"{entry.name}:")
            _report_experiment(timings[entry.name], Path(args.out, entry.name))
        print(f"the study took {time.perf_counter() - began:.0f} s; wrote {args.out}/rooms.csv and summary.md")
    else:
        config = load_experiment(args.config, scenarios=args.scenarios)
        _report_experiment(run_experiment(config, args.out, **options), Path(args.out))
    print(Path(args.out, "summary.md").read_text())
    return 0


def _report_experiment(timings: dict, out: Path) -> None:
    from fallplan.viz.figures import experiment_figures

    for name in ("dataset_s", "models_s", "patients_s"):
        if name in timings:
            print(f"built the {name.removesuffix('_s')} in {timings[name]:.0f} s")
    print(f"ran {timings['scenarios_run']} scenarios in {timings['scenarios_s']:.0f} s")
    figures = experiment_figures(out)
    print(f"wrote {out}/points.csv, summary.csv, summary.md and {len(figures)} figures in {out}/figures")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fallplan", description="Risk-aware walker delivery to prevent patient falls.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    room = commands.add_parser("room", help="inspect room files")
    room_commands = room.add_subparsers(dest="room_command", required=True, metavar="ACTION")
    check = room_commands.add_parser("check", help="validate a room file and print a summary")
    check.add_argument("room", help="room YAML file")
    check.set_defaults(handler=_cmd_room_check)
    herd = room_commands.add_parser(
        "import-herd", help="read a design-study blueprint (PNG with QR-tagged objects) into a room file"
    )
    herd.add_argument("day", help="the day blueprint, e.g. Room-2-Inboard-Footwall_day.png")
    herd.add_argument("--night", help="its night blueprint: its lights go into a second file, ROOM_night.yaml")
    herd.add_argument("--out", required=True, help="room YAML file to write")
    herd.set_defaults(handler=_cmd_room_import_herd)

    riskmap = commands.add_parser("riskmap", help="compute a room's baseline fall-score grid")
    riskmap.add_argument("room", help="room YAML file")
    riskmap.add_argument("--resolution", type=_positive_float, default=0.2, help="grid spacing in metres (default 0.2)")
    riskmap.add_argument(
        "--out", required=True, help="CSV file: row i, column j = value at origin + (i, j) * resolution"
    )
    riskmap.add_argument("--png", help="also save a heat map as PNG")
    riskmap.set_defaults(handler=_cmd_riskmap)

    generate = commands.add_parser("generate", help="generate a synthetic patient dataset")
    generate.add_argument("--room", required=True, help="room YAML file")
    generate.add_argument("--pairs", default="all", help='"all" or "START:GOAL,START:GOAL" (default all)')
    generate.add_argument(
        "--per-pair", type=_positive_int, default=20, help="trajectories per pair and mode (default 20)"
    )
    generate.add_argument("--mode", choices=("unaided", "aided", "both"), default="both")
    generate.add_argument("--seed", type=_seed, default=0)
    generate.add_argument("--workers", type=_positive_int, default=1, help="local worker processes (default 1)")
    generate.add_argument("--scheduler", help="Dask scheduler address (runs on the cluster instead)")
    generate.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    generate.add_argument("--config", help="YAML file of generator settings (see fallplan.patient.GeneratorConfig)")
    generate.add_argument("--solver", choices=("snopt", "ipopt"), help="override the solver")
    generate.add_argument(
        "--test-fraction", type=_fraction, default=0.2, help="share of each pair held out as test (default 0.2)"
    )
    generate.add_argument("--no-progress", action="store_true", help="no progress bar")
    generate.add_argument("--out", required=True, help="output folder (must be empty unless --resume)")
    generate.set_defaults(handler=_cmd_generate)

    export = commands.add_parser("export-csv", help="export a dataset as text")
    export.add_argument("dataset", help="dataset folder")
    export.add_argument("--format", choices=("ethucy", "points"), default="ethucy")
    export.add_argument("--split", choices=("train", "test"), help="only this split")
    export.add_argument("--out", required=True, help="output file")
    export.set_defaults(handler=_cmd_export_csv)

    train = commands.add_parser("train", help="fit the GP motion models of a dataset")
    train.add_argument("dataset", help="dataset folder (from fallplan generate)")
    train.add_argument("--room", help="room YAML file (default: the one named in the dataset's manifest)")
    train.add_argument("--max-points", type=_positive_int, default=600, help="training points per GP (default 600)")
    train.add_argument("--prior-mean", choices=("zero", "goal_directed"), default="zero")
    train.add_argument(
        "--validation-fraction",
        type=_fraction,
        default=0.2,
        help="share of each goal's walks held out to calibrate the variance, the step correlation and the"
        " predictive density's scale and floor (the density also on the cross-fitted rest of the walks;"
        " default 0.2; 0: no calibration)",
    )
    train.add_argument("--seed", type=_seed, default=0)
    train.add_argument("--out", required=True, help="model folder")
    train.set_defaults(handler=_cmd_train)

    evaluate = commands.add_parser("evaluate-prediction", help="intent accuracy, ADE/FDE and NLL on a dataset split")
    evaluate.add_argument("models", help="model folder (from fallplan train)")
    evaluate.add_argument("dataset", help="dataset folder")
    evaluate.add_argument(
        "--split", choices=("train", "test", "all"), default="test", help="walks to evaluate ('all' for another style)"
    )
    evaluate.add_argument("--room", help="room YAML file (default: the one named in the dataset's manifest)")
    evaluate.add_argument("--field-resolution", type=_positive_float, default=0.05, help="cached field grid (m)")
    evaluate.add_argument("--out", required=True, help="CSV file")
    evaluate.set_defaults(handler=_cmd_evaluate_prediction)

    simulate = commands.add_parser("simulate", help="run one closed-loop scenario")
    simulate.add_argument("--room", required=True, help="room YAML file")
    simulate.add_argument("--models", required=True, help="model folder (from fallplan train)")
    simulate.add_argument("--dataset", help="dataset whose test walks are the true patients (default: the models')")
    simulate.add_argument("--start", required=True, help="the patient's start place, e.g. Bed_R")
    simulate.add_argument(
        "--method", default="mean_cvar", help="none, deterministic, expected, cvar, mean_cvar or worst_case"
    )
    simulate.add_argument("--seed", type=_seed, default=0)
    simulate.add_argument("--robot-start", help="one of the room's robot_starts (default the first)")
    simulate.add_argument("--cem", choices=("robust", "paper"), default="robust")
    simulate.add_argument("--out", required=True, help="output folder")
    simulate.add_argument(
        "--engine",
        choices=("loop", "drake"),
        default="loop",
        help="the plain loop, or a Drake Diagram run by Simulator (the same result)",
    )
    simulate.add_argument("--live", action="store_true", help="with --engine drake: watch it in Meshcat as it runs")
    simulate.add_argument(
        "--realtime-rate", type=_positive_float, default=1.0, help="with --live: simulated seconds per second (1)"
    )
    simulate.add_argument("--html", help="with --engine drake: write the run's Meshcat recording to this HTML file")
    simulate.add_argument("--top", action="store_true", help="with --live or --html: a top view")
    simulate.set_defaults(handler=_cmd_simulate)

    experiment = commands.add_parser("experiment", help="run the paper's experiment (or any sweep config)")
    experiment.add_argument("--config", required=True, help="experiment YAML, e.g. experiments/paper.yaml")
    experiment.add_argument("--scenarios", type=_positive_int, help="scenarios per start (overrides the config)")
    experiment.add_argument("--workers", type=_positive_int, default=1, help="local worker processes (default 1)")
    experiment.add_argument("--scheduler", help="Dask scheduler address (runs on the cluster instead)")
    experiment.add_argument("--no-progress", action="store_true", help="no progress bar")
    experiment.add_argument("--out", required=True, help="output folder (a rerun resumes)")
    experiment.set_defaults(handler=_cmd_experiment)

    for name, text in (
        ("replay", "write a scenario's Meshcat replay as one HTML file"),
        ("view", "show a scenario in Meshcat, live"),
    ):
        command = commands.add_parser(name, help=text)
        command.add_argument("scenario", help="scenario folder (from fallplan simulate or an experiment)")
        command.add_argument("--room", help="room YAML file (default: the bundled room the scenario names)")
        command.add_argument("--top", action="store_true", help="a top view")
        if name == "replay":
            command.add_argument("--html", required=True, help="HTML file to write")
            command.set_defaults(handler=_cmd_replay)
        else:
            command.add_argument(
                "--port", type=_port, default=0, help="Meshcat port on localhost (default 0: any free port)"
            )
            command.set_defaults(handler=_cmd_view)

    demo = commands.add_parser("demo", help="run the main pipeline on the bundled room")
    demo.add_argument("--out", default="demo-out", help="output folder (default demo-out)")
    demo.add_argument("--workers", type=_positive_int, default=2, help="local worker processes (default 2)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.set_defaults(handler=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.handler(args)
        sys.stdout.flush()  # inside the try: a closed pipe shows here, not at the interpreter's exit
        return code
    except FallplanError as error:
        print(f"error: {one_line(str(error))}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # whoever read our output stopped reading (e.g. `| head -1`)
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - the interpreter's final flush must not fail again
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
