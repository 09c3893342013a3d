"""The room and its fall-risk map: load room2, score the floor, and score a walk with and without a walker."""

import numpy as np
from _common import ROOM, output_folder

from fallplan.fallrisk import WALKING, FallRiskModel
from fallplan.room import load_room
from fallplan.viz.riskmap import plot_risk_map

out = output_folder(__doc__)
room = load_room(ROOM)
model = FallRiskModel(room, resolution=0.2)
baseline = model.baseline_grid()
print(f"{room.name}: {len(room.furniture)} pieces of furniture, {len(room.places)} places")
print(f"baseline fall score on the floor: {baseline[baseline > 0].min():.2f} .. {baseline.max():.2f}")

walk = np.linspace(room.place("Bed_R").start.pose.xy, room.place("Toilet").goal.pose.xy, 12)
for aided in (False, True):
    scores = model.score_points(walk, aided=aided, activity=WALKING)
    print(f"walk from Bed_R to the toilet, {'with' if aided else 'without'} a walker: mean score {scores.mean():.2f}")

plot_risk_map(FallRiskModel(room, resolution=0.05), out / "riskmap.png", title="room2 baseline fall score")
print(f"wrote {out / 'riskmap.png'}")
