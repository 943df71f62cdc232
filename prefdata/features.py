"""The visible feature a ``biased`` teacher judges by instead of the task reward.

A person watching two clips sees how the body moves long before they can weigh the task's reward
terms, so the biased teacher (``prefdata.teachers``) sums one per-step feature of each segment and
prefers the larger sum. The feature is read from the observation by the keys the dataset records in
its ``obs_keys`` attribute (dm_control's key order, or Meta-world's flat vector):

| observations | feature | why it misleads |
|---|---|---|
| walker (``height``) | torso height | standing tall is not walking |
| cheetah (``position``) | torso height (root z, position[0]) | a bouncing torso is not running |
| quadruped (``torso_upright``) | torso uprightness | upright but still is not walking |
| Meta-world (``metaworld[39]``) | minus the gripper-to-object distance (obs 0:3 vs 4:7) | reaching is not opening |
| synthetic (``state``) | the first state coordinate | the true reward is a nonlinear mix of all |
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from prefdata.common.errors import PrefDataError


def _key_offsets(obs_keys: Sequence[str]) -> dict[str, tuple[int, int]]:
    """``["orientations[14]", "height[1]"]`` -> {"orientations": (0, 14), "height": (14, 1)}; keys without
    a size (an import's ``observations``) make the layout unknown: {}."""
    out, at = {}, 0
    for key in obs_keys:
        name, _, size = str(key).partition("[")
        if not size.rstrip("]").isdigit():
            return {}
        n = int(size.rstrip("]"))
        out[name] = (at, n)
        at += n
    return out


def describe(obs_keys: Sequence[str]) -> str | None:
    """What the biased teacher judges by for these observations, or None when nothing is known."""
    keys = _key_offsets(obs_keys)
    if "height" in keys:
        return "torso height (height[0])"
    if "torso_upright" in keys:
        return "torso uprightness (torso_upright[0])"
    if "position" in keys and "velocity" in keys:
        return "torso height (position[0], root z)"
    if "metaworld" in keys:
        return "minus the gripper-to-object distance (obs[0:3] vs obs[4:7])"
    if "state" in keys:
        return "the first state coordinate (state[0])"
    return None


def visible_feature(obs_keys: Sequence[str], obs: np.ndarray) -> np.ndarray:
    """The per-step feature of observations ``obs: (S, obs_dim)`` -> (S,) float64."""
    keys = _key_offsets(obs_keys)
    obs = np.asarray(obs, dtype=np.float64)
    for name in ("height", "torso_upright", "position", "state"):
        if name in keys and (name != "position" or "velocity" in keys):
            return obs[:, keys[name][0]].copy()
    if "metaworld" in keys:
        return -np.linalg.norm(obs[:, 0:3] - obs[:, 4:7], axis=1)
    raise PrefDataError(f"features: no visible feature is known for observations {list(obs_keys)}; "
                        "the biased teacher needs one (see prefdata.features)")
