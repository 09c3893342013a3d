# The paper's experiment with enough patients to decide (Section IV-B): room2, four initial patient poses,
# 100 scenarios each (a distinct patient each), every method on the same patients. Paths are relative to this file.
#   fallplan experiment --config experiments/paper_100.yaml --workers 2 --out out/paper/experiment_100
room: room2                       # the bundled room (or a path to a room YAML)
dataset:                          # the training walks; generated when missing (fallplan generate)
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
patients:                         # the true patients: one distinct walk per scenario, generated when missing
  out: ../out/paper/patients_100  # goals from each start's prior, the dataset's generator settings
  seed: 1                         # not the dataset's seed: no training walk comes back
starts: [Bed_R, Bed_L, Toilet, Chair-Visitor]
scenarios: 100
methods: [none, deterministic, expected, cvar, mean_cvar]
seed: 0
scenario:
  robot_start: main_door          # robot (6.1, 2.9), walker ahead of it, as in the reference README
  cem: paper                      # N = 100, elite 10 %, KL stop 0.2, nothing else; "robust" adds restarts
  objective:
    handoff:                      # one rule for planning and execution (fallplan/planning/handoff_rule.py)
      reach_m: default            # sqrt(0.2) m, the authors' simulated patient; "authors" is their planner's sqrt(0.4)
      line_of_sight: true         # no hand-off across a wall or furniture
      wait_for_t_i: true          # the hand-off happens at t_I or later
  replan:
    commit_margin: 0.05           # keep the current intervention unless a new one is 5 % better (null: never keep)
    keep_tolerance_m: 0.25
