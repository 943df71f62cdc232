"""datasets/walker_gait.py: per episode, true return, torso height and forward speed, as a user runs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from prefdata.format import PreferenceDataset
from tests.conftest import make_dataset

SCRIPT = Path(__file__).resolve().parent.parent / "datasets" / "walker_gait.py"


def run(*args, cwd):
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True)


def test_reports_each_heldout_episode_from_walker_shaped_observations(tmp_path):
    make_dataset(tmp_path / "w.h5", n=20, heldout=3, episodes=2, obs_dim=24, act_dim=6)
    r = run("w.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = [line.split("|")[1:-1] for line in r.stdout.splitlines()[2:]]
    with PreferenceDataset(tmp_path / "w.h5") as ds:
        held = ds.heldout
    assert len(rows) == len(held.offsets) - 1 == 3
    a, b = held.offsets[1], held.offsets[2]
    assert float(rows[1][1]) == round(float(held.reward[a:b].sum()), 1)
    assert float(rows[1][2]) == round(float(held.obs[a:b, 14].mean()), 2)
    assert float(rows[1][4]) == round(float(held.obs[a:b, 16].mean()), 2)
    assert 0 <= float(rows[1][3]) <= 1
    pool = run("w.h5", "--part", "pool", cwd=tmp_path)
    assert pool.returncode == 0 and len(pool.stdout.splitlines()) == 2 + 2


def test_other_observations_are_refused_in_one_line(tmp_path):
    make_dataset(tmp_path / "s.h5", n=20, heldout=1, episodes=2)
    r = run("s.h5", cwd=tmp_path)
    assert r.returncode == 2 and "not walker's 24" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    missing = run("nothing.h5", cwd=tmp_path)
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
    assert np.array([p.name for p in tmp_path.iterdir()]).tolist() == ["s.h5"]
