"""A small cell function for the sweep's tests: a linear reward fitted by a few Adam steps on the
dataset's pairs, scored against the oracle labels. Real torch training, seeded from the config."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import torch

import prefdata
from prefdata.common.errors import PrefDataError

_DEFAULTS = {"seed": 0, "steps": 20, "lr": 0.05, "mixup": "none"}
FAIL = "SWEEP_TOY_FAIL_SEED"
"""Environment variables naming a seed on which the cell raises, kills its own worker process, or
kills the process that started the sweep: faults injected without changing any cell's identity."""
CRASH = "SWEEP_TOY_CRASH_SEED"
KILL_DRIVER = "SWEEP_TOY_KILL_DRIVER_SEED"


def resolve(params: dict) -> dict:
    unknown = sorted(set(params) - set(_DEFAULTS))
    if unknown:
        raise PrefDataError(f"toy cell: unknown setting(s) {', '.join(unknown)}")
    return {**_DEFAULTS, **params}


def run(dataset: Path, config: dict, workdir: Path) -> dict:
    seed = str(config["seed"])
    if os.environ.get(FAIL) == seed:
        raise ValueError(f"toy cell told to fail on seed {seed}")
    if os.environ.get(CRASH) == seed:
        os._exit(3)
    if os.environ.get(KILL_DRIVER) == seed:
        os.kill(os.getppid(), signal.SIGKILL)
        os._exit(3)
    with prefdata.load(dataset) as ds:
        arrays = ds.pair_arrays()
    obs = torch.from_numpy(np.concatenate([arrays["obs"], arrays["act"]], axis=-1))  # (N, 2, H, d)
    label = torch.from_numpy(arrays["label"][:, 1].astype(np.float32))
    oracle = torch.from_numpy(arrays["oracle_label"][:, 1].astype(np.float32))
    g = torch.Generator().manual_seed(int(config["seed"]))
    w = (0.01 * torch.randn(obs.shape[-1], generator=g)).requires_grad_()
    opt = torch.optim.Adam([w], lr=config["lr"])
    for _ in range(config["steps"]):
        idx = torch.randint(len(label), (64,), generator=g)
        logits = (obs[idx] @ w).sum(-1)  # (64, 2)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits[:, 1] - logits[:, 0], label[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        logits = (obs @ w).sum(-1)
        pred = (logits[:, 1] > logits[:, 0]).float()
    torch.save(w.detach(), workdir / "w.pt")
    return {"accuracy_oracle": float((pred == oracle).float().mean()), "final_loss": float(loss.detach()),
            "threads": torch.get_num_threads()}
