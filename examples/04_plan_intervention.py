"""Decision: where and when to bring the walker, by expected cost and by mean + CVaR, and the robot's motion."""

from _common import ROOM, output_folder, small_models

from fallplan.planning.planners import make_planner
from fallplan.prediction import CachedField
from fallplan.prediction.training import load_models
from fallplan.robot import RobotMotionPlanner
from fallplan.room import load_room
from fallplan.sim.replan import Replanner

out = output_folder(__doc__)
room = load_room(ROOM)
_, models = load_models(small_models(out))
lower, upper = room.bounds
fields = {mode: CachedField(model, lower, upper, 0.05) for mode, model in models.items()}
robot = RobotMotionPlanner(room)
patient = room.place("Bed_R").start.pose.xy

for method in ("expected", "mean_cvar"):
    replanner = Replanner(room, fields, make_planner(method), "Bed_R", robot=robot)
    state = replanner.observe(replanner.initial_state(), patient)
    _, decision = replanner.replan(state, room.robot_starts[0].robot, seed=0)
    i, plan = decision.proposed, decision.robot_plan  # the planner's choice (executed once the robot can)
    print(
        f"{method:>9}: walker at ({i.x:.2f}, {i.y:.2f}) m by {i.t:.1f} s; objective {i.cost:.1f} "
        f"(no walker {i.no_intervention_cost:.1f}); replan {1000 * decision.total_latency_s:.0f} ms"
    )
    if plan is not None:
        print(
            f"{'':>11}robot arrives after {plan.arrival_time:.1f} s "
            f"along {plan.path_length:.2f} m (c_M {plan.cost:.1f})"
        )
    else:
        print(f"{'':>11}no robot motion this replan: {decision.robot_plan_error}")
(out / "decision.txt").write_text(f"{i.x} {i.y} {i.t}\n")
print(f"wrote {out / 'decision.txt'}")
