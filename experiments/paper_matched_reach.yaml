# The paper's experiment with one change: the planner assumes the hand-off reach that the
# execution uses (0.45 m) instead of the authors' 0.63 m. Same dataset, models and patients.
#   fallplan experiment --config experiments/paper_matched_reach.yaml --workers 2 --out out/paper/experiment_matched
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
cem: paper
planning_reach_m: 0.447          # plan with the reach the execution uses (sqrt(0.2) m), not the authors' sqrt(0.4)
