# The paper's experiment (Section IV-B and the supplement): room2, four initial patient poses,
# 20 scenarios each, every method on the same scenarios. Paths are relative to this file.
#   fallplan experiment --config experiments/paper.yaml --workers 2 --out out/paper/experiment
room: room2                       # the bundled room (or a path to a room YAML)
dataset:                          # generated when missing (fallplan generate with these settings)
  out: ../out/paper/dataset
  pairs: all
  per_pair: 20
  mode: both
  seed: 0
models:                           # trained when missing (fallplan train)
  out: ../out/paper/models
  max_points: 600
  prior_mean: zero
  seed: 0
starts: [Bed_R, Bed_L, Toilet, Chair-Visitor]
scenarios: 20
methods: [none, deterministic, expected, cvar, mean_cvar]
seed: 0
robot_start: main_door            # robot (6.1, 2.9), walker ahead of it, as in the reference README
cem: paper                        # N = 100, elite 10 %, KL stop 0.2; "robust" adds restarts
