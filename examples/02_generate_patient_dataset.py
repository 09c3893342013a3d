"""Synthetic patients: walks from Bed_R, unaided and with a walker, solved as trajectory optimisations (SNOPT)."""

import numpy as np
from _common import output_folder, small_dataset

out = output_folder(__doc__)
dataset = small_dataset(out)
print(f"{len(dataset)} trajectories in {out / 'dataset'}")
for aided in (False, True):
    walks = dataset.trajectories(aided=aided)
    speeds = np.concatenate([w.speed for w in walks])
    print(
        f"{'aided' if aided else 'unaided'}: {len(walks)} walks, goals {sorted({w.goal for w in walks})}, "
        f"mean duration {np.mean([w.t[-1] - w.t[0] for w in walks]):.1f} s, top speed {speeds.max():.2f} m/s"
    )
