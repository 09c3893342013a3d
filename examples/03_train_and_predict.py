"""Prediction: GP motion models per goal, intent from observed steps, and sampled futures."""

import numpy as np
from _common import ROOM, output_folder, small_dataset, small_models

from fallplan.prediction import CachedField, IntentEstimator, TrajectorySampler
from fallplan.prediction.training import load_models
from fallplan.room import load_room

out = output_folder(__doc__)
room = load_room(ROOM)
_, models = load_models(small_models(out))
lower, upper = room.bounds
field = CachedField(models["unaided"], lower, upper, 0.05)
goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}

walk = small_dataset(out).trajectories(split="test", aided=False)[0]
intent = IntentEstimator(room.goals_of("Bed_R"))
for previous, current in zip(walk.xy[:8], walk.xy[1:9]):
    intent.update_from_field(field, previous, current)
print(f"true goal {walk.goal}; intent after 8 steps: " + ", ".join(f"{g} {p:.2f}" for g, p in intent.as_dict().items()))

prediction = TrajectorySampler(field, goal_xy, samples_per_goal=20, horizon=10).sample(
    walk.xy[8], intent.as_dict(), seed=0
)
truth = walk.xy[8 : 8 + prediction.horizon + 1]
error = np.linalg.norm(prediction.positions[:, : len(truth)] - truth, axis=2).mean(axis=1)
print(
    f"{prediction.n_samples} sampled futures; best sample's mean error {error.min():.2f} m, "
    f"weighted mean {np.sum(prediction.weights * error):.2f} m"
)
np.savez(out / "prediction.npz", positions=prediction.positions, weights=prediction.weights)
print(f"wrote {out / 'prediction.npz'}")
