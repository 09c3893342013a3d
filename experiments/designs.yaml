# Which room design, and which robot start, prevents most falls: the paper's protocol in the bundled
# rooms and in the design study's blueprints (imported with `fallplan room import-herd` when missing;
# they are not shipped: the paths point at ../shared/reference/herd beside the checkout).
#   fallplan experiment --config experiments/designs.yaml --workers 2 --scenarios 4 --out out/designs
# Per room: OUT/NAME/ is a whole experiment (its summary.md); OUT/summary.md and OUT/rooms.csv compare the rooms.
rooms:
  - {name: room2, room: room2, robot_start: main_door}
  - {name: outboard, room: outboard, robot_start: main_door}
  - {name: J-M-Outboard-Footwall, blueprint: ../../shared/reference/herd/J-M-Outboard-Footwall_day.png}
  - {name: Room-1-Outboard-Footwall, blueprint: ../../shared/reference/herd/Room-1-Outboard-Footwall_day.png}
  - {name: Room-2-Inboard-Footwall, blueprint: ../../shared/reference/herd/Room-2-Inboard-Footwall_day.png}
  - {name: Room-3-Inboard-Headwall, blueprint: ../../shared/reference/herd/Room-3-Inboard-Headwall_day.png}
  - {name: Room-4-Nested, blueprint: ../../shared/reference/herd/Room-4-Nested_day.png}
dataset:                          # per room: walks from the study's starts to each of their goals
  out: ../out/designs/{room}/dataset
  pairs: starts
  per_pair: 6
  mode: both
  seed: 0
models:
  out: ../out/designs/{room}/models
  max_points: 600
  prior_mean: zero
  seed: 0
patients:                         # one distinct walk per scenario, not a training walk
  out: ../out/designs/{room}/patients
  seed: 1
starts: [Bed_R, Bed_L]            # both bed sides: every room here has them
scenarios: 20
methods: [none, deterministic, expected, cvar, mean_cvar]
seed: 0
scenario:
  cem: paper
  objective:
    handoff:
      reach_m: default
      line_of_sight: true
      wait_for_t_i: true
  replan:
    commit_margin: 0.05
    keep_tolerance_m: 0.25
