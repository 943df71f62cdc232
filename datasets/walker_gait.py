"""Is a walker policy walking, or crawling forward? Per episode of a dataset (a pebble-finetune
run's labels.h5: one held-out episode per evaluation; or any walker dataset's pool), its true
return, torso height and forward speed.

walker-walk pays stand x (5 x move + 1) / 6 a step: stand is near 1 only with the torso at 1.2 m or
higher (it falls to about a quarter, the upright term alone, well below), move is 1 at 1 m/s forward.
So a policy that moves at 1 m/s with its torso at 0.5 m earns about 250 an episode of 1000 steps,
however well it moves: a learned reward that pays for speed and not for height stops there.

    python datasets/walker_gait.py runs/pebble/labels.h5 [--part heldout|pool]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from prefdata.common.errors import PrefDataError  # noqa: E402
from prefdata.format import PreferenceDataset  # noqa: E402

# walker's observation, flattened in dm_control's key order: orientations (14), height (1), velocity (9:
# qvel of rootz, rootx, rooty, then the six joints).
HEIGHT, SPEED, OBS_DIM = 14, 16, 24
STAND_HEIGHT = 1.2


def gait(path: Path, part: str) -> list[dict]:
    with PreferenceDataset(path) as ds:
        if part == "heldout" and not ds.has_heldout:
            raise PrefDataError(f"{path} has no held-out episodes: give --part pool")
        episodes = ds.heldout if part == "heldout" else ds.pool
    if episodes.obs.shape[1] != OBS_DIM:
        raise PrefDataError(f"{path}: observations of {episodes.obs.shape[1]} dimensions, not walker's {OBS_DIM}")
    rows = []
    for i in range(len(episodes.offsets) - 1):
        a, b = episodes.offsets[i], episodes.offsets[i + 1]
        obs = episodes.obs[a:b]
        rows.append({"source": str(episodes.source_policy[i]), "return": float(episodes.reward[a:b].sum()),
                     "height": float(obs[:, HEIGHT].mean()), "standing": float(np.mean(obs[:, HEIGHT] >= STAND_HEIGHT)),
                     "speed": float(obs[:, SPEED].mean())})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", type=Path)
    p.add_argument("--part", choices=("heldout", "pool"), default="heldout")
    args = p.parse_args(argv)
    try:
        rows = gait(args.dataset, args.part)
    except PrefDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("| episode | true return | mean torso height (m) | steps standing (>= 1.2 m) | mean forward speed (m/s) |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['source']} | {r['return']:.1f} | {r['height']:.2f} | {r['standing']:.2f} | {r['speed']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
