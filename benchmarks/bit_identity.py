"""Same seed, same weights: reward-train with every method, the online reward update, and short
pebble-finetune runs, dumped to one file so that two versions of the code can be compared tensor by
tensor (torch.equal) and metric by metric.

    python benchmarks/bit_identity.py dump OUT.safetensors      # with the code under test on sys.path
    python benchmarks/bit_identity.py compare A.safetensors B.safetensors
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

RUNS = {
    "pebble": dict(method="pebble"),
    "mcp": dict(method="pebble", mixup="beta=8"),
    "mcp-adapt": dict(method="pebble", mixup="beta=8,adapt=calibration"),
    "mcp-batched": dict(method="pebble", mixup="beta=8,lambda=per-pair", ensemble="batched"),
    "surf": dict(method="surf,crop=10-18,mu=2"),
    "surf-mcp": dict(method="surf,crop=10-18", mixup="beta=8,mode=mixed-only"),
    "smooth": dict(method="smooth"),
    "gce": dict(method="gce"),
    "sce": dict(method="sce"),
    "forward": dict(method="forward"),
    "forward-eps": dict(method="forward,eps=0.1"),
    "coteach": dict(method="coteach,warmup=2"),
    "coteach-batched": dict(method="coteach,warmup=2", ensemble="batched"),
    "rime": dict(method="rime"),
    "rime-mcp": dict(method="rime", mixup="beta=8", schedule="mcp"),
}
FINETUNE = {
    "pebble": dict(mixup="none"),
    "mcp": dict(mixup="beta=8"),
    "rime": dict(mixup="none", reward_method="rime"),
}
"""Short pebble-finetune runs on walker (a simulator): the final reward run's weights."""
ONLINE = {
    "pebble": dict(method="pebble", mixup="none"),
    "mcp": dict(method="pebble", mixup="beta=8", schedule="mcp"),
    "rime": dict(method="rime", mixup="none"),
    "coteach": dict(method="coteach", mixup="none"),
    "surf": dict(method="surf,crop=10-18", mixup="none"),
}


def dump(out: str) -> None:
    from safetensors.torch import load_file

    from prefdata.generate import GenerateConfig, generate
    from prefdata.synthetic import SyntheticSource
    from prefdata.teachers import Annotator, parse_teacher
    from reward_learning.mixup import parse_mixup
    from reward_learning.online.reward_update import LearnedReward
    from reward_learning.trainer import TrainConfig, train

    result: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        params = parse_teacher("mistake,eps_mistake=0.2")
        data = generate(SyntheticSource(episode_length=60),
                        GenerateConfig(n_pairs=300, annotators=[Annotator(params.name, params)], n_pool_episodes=6,
                                       n_heldout=2, seed=3, segment_length=20), Path(tmp) / "d.h5")
        for name, kw in RUNS.items():
            config = TrainConfig(hidden=32, layers=2, members=3, batch=32, epochs=4, seed=7, **kw)
            run = train(data, config, Path(tmp) / name)
            for k, v in load_file(str(run / "weights.safetensors")).items():
                result[f"train/{name}/{k}"] = v
            lines = (run / "metrics.jsonl").read_text().splitlines()
            result[f"train/{name}/metrics"] = [{k: v for k, v in __import__("json").loads(x).items() if k != "seconds"}
                                               for x in lines]
        rng = np.random.default_rng(0)
        obs, act = rng.normal(size=(400, 5)).astype(np.float32), rng.normal(size=(400, 2)).astype(np.float32)
        for name, kw in ONLINE.items():
            mixup = parse_mixup(kw["mixup"]).resolve("synthetic")
            config = TrainConfig(hidden=32, layers=2, members=3, batch=16, epochs=3, val_fraction=0.0,
                                 method=kw["method"], mixup=kw["mixup"], schedule=kw.get("schedule", "pebble"))
            reward = LearnedReward.fresh(5, 2, config, mixup, np.random.SeedSequence(11))
            for session in range(3):
                n = 40 * (session + 1)
                start = rng.integers(0, 380, size=(n, 2)).astype(np.int64)
                label = np.eye(2, dtype=np.float32)[rng.integers(0, 2, size=n)]
                u = reward.update(obs, act, start, label, 20)
                result[f"online/{name}/update{session}"] = {k: v for k, v in u.items() if k != "seconds"}
            state = reward.state_dict()
            for k, v in state["ensemble"].items():
                result[f"online/{name}/{k}"] = v
            result[f"online/{name}/method_state"] = state["method_state"]
            result[f"online/{name}/rngs"] = state["rngs"]
            result[f"online/{name}/predict"] = torch.from_numpy(reward.predict(obs, act))
        from reward_learning.online.finetune import FinetuneConfig, finetune

        for name, kw in FINETUNE.items():
            config = FinetuneConfig(env="walker", teacher="mistake", steps=1500, seed_steps=500, unsup_steps=250,
                                    interval=250, queries=10, feedback=30, segment_length=20, sac_hidden=(32, 32),
                                    sac_batch=64, reward_hidden=32, reward_layers=2, reward_epochs=5, reset_updates=20,
                                    eval_every=1500, eval_episodes=1, checkpoint_every=1500, **kw)
            run = Path(tmp) / f"ft-{name}"
            finetune(config, run)
            for k, v in load_file(str(run / "reward" / "weights.safetensors")).items():
                result[f"finetune/{name}/{k}"] = v
    from prefdata.common.checkpoint import save_state

    save_state(out, result)  # pickle-free: a dump handed over is safe to compare
    print(f"wrote {out}: {len(result)} entries")


def same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    return a == b


def compare(a_path: str, b_path: str) -> int:
    from prefdata.common.checkpoint import load_state

    a, b = load_state(a_path), load_state(b_path)
    bad = sorted(k for k in set(a) | set(b) if k not in a or k not in b or not same(a[k], b[k]))
    tensors = sum(isinstance(v, torch.Tensor) for v in a.values())
    print(f"{len(a)} entries ({tensors} tensors) compared; {len(bad)} differ")
    for k in bad:
        print("  differs:", k)
    return 1 if bad else 0


if __name__ == "__main__":
    if sys.argv[1] == "dump":
        dump(sys.argv[2])
    else:
        sys.exit(compare(sys.argv[2], sys.argv[3]))
