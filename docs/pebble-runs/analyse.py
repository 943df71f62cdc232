"""Rank agreement of each run's final reward with the true return on the run's held-out episodes
(one evaluation episode per evaluation of the agent). From the repository root, after reproduce.sh:

    python docs/pebble-runs/analyse.py RUN_NAME...   (folders under runs/)
"""

import sys

import numpy as np
from scipy.stats import spearmanr

import prefdata
import reward_learning

for run in sys.argv[1:]:
    model = reward_learning.load(f"runs/{run}/reward")
    with prefdata.load(f"runs/{run}/labels.h5") as ds:
        h = ds.heldout
        learned = np.add.reduceat(model.predict(h.obs, h.act).astype(np.float64), h.offsets[:-1])
        print(f"{run}: {h.n_episodes} held-out agent episodes, Spearman(true, learned) = "
              f"{spearmanr(h.returns(), learned)[0]:.3f}; {len(ds)} labels, {int(ds.table.corrupted.sum())} "
              "flipped by the teacher")
