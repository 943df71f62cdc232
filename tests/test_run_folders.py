"""Run folders and output files: the marker that --force and resume require, pickle-free
checkpoints, atomic writes (permissions, stale temporaries) and damaged datasets."""

from __future__ import annotations

import builtins
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch

from prefdata.common.atomic import atomic_path
from prefdata.common.checkpoint import load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.common.runfolder import MARKER, RunFolder
from tests.conftest import make_dataset

TINY_TRAIN = ["--hidden", "8", "--layers", "1", "--epochs", "1"]


def run(*argv, cwd):
    return subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, timeout=300)


class Payload:
    """Unpickling this creates the file ``path``: proof that a pickle from the folder was loaded."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return builtins.open, (self.path, "w")


@pytest.mark.slow
def test_force_replaces_only_what_the_project_wrote(tmp_path):
    make_dataset(tmp_path / "d.h5", n=60)
    first = run("reward-train", "d.h5", "--out", "runs/a", *TINY_TRAIN, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "runs/a" / MARKER).is_file()
    assert run("reward-train", "d.h5", "--out", "runs/a", "--force", *TINY_TRAIN, cwd=tmp_path).returncode == 0

    (tmp_path / "runs/a/notes.txt").write_text("mine")
    refused = run("reward-train", "d.h5", "--out", "runs/a", "--force", *TINY_TRAIN, cwd=tmp_path)
    assert refused.returncode == 2
    assert refused.stderr.count("\n") == 1 and "notes.txt" in refused.stderr and "Traceback" not in refused.stderr
    assert (tmp_path / "runs/a/notes.txt").read_text() == "mine" and (tmp_path / "runs/a/weights.safetensors").exists()

    (tmp_path / "plain").mkdir()
    (tmp_path / "plain/config.json").write_text("{}")
    refused = run("reward-train", "d.h5", "--out", "plain", "--force", *TINY_TRAIN, cwd=tmp_path)
    assert refused.returncode == 2 and MARKER in refused.stderr and refused.stderr.count("\n") == 1
    assert (tmp_path / "plain/config.json").read_text() == "{}"


@pytest.mark.slow
def test_a_pickle_checkpoint_is_never_loaded(tmp_path):
    for kind, files in (("train-policy", ["config.json", "checkpoint.pt"]),
                        ("pebble-finetune", ["config.json", "checkpoint.pt"])):
        folder = RunFolder(tmp_path / kind, kind, files)
        folder.create("unfinished")
        (folder / "checkpoint.pt").write_bytes(pickle.dumps({"agent": Payload(tmp_path / f"pwned-{kind}")}))
    policy = run("prefdata", "train-policy", "--env", "cheetah", "--steps", "10", "--out", "train-policy",
                 cwd=tmp_path)
    online = run("pebble-finetune", "--env", "walker", "--steps", "10", "--out", "pebble-finetune", "--resume",
                 cwd=tmp_path)
    for result in (policy, online):
        assert result.returncode == 2 and "checkpoint.pt" in result.stderr and "Traceback" not in result.stderr
    assert not list(tmp_path.glob("pwned-*"))


def test_state_files_round_trip_without_pickle(tmp_path):
    rng = np.random.default_rng(7)
    rng.random(3)
    opt = torch.optim.Adam([torch.nn.Parameter(torch.ones(2))])
    opt.zero_grad()
    opt.param_groups[0]["params"][0].sum().backward()
    opt.step()
    state = {"rng": rng.bit_generator.state, "opt": opt.state_dict(), "steps": np.int64(5), "x": np.float32(0.5),
             "order": np.arange(6, dtype=np.int64)[::2], "pair": (1, "a"), "none": None, "nan": float("nan"),
             "generator": torch.Generator().manual_seed(3).get_state()}
    back = load_state(save_state(tmp_path / "s.safetensors", state))
    assert back["rng"] == state["rng"] and back["pair"] == (1, "a") and back["none"] is None
    assert isinstance(back["x"], np.float32) and back["x"] == 0.5 and back["steps"] == 5
    np.testing.assert_array_equal(back["order"], [0, 2, 4])
    assert torch.equal(back["generator"], state["generator"]) and np.isnan(back["nan"])
    assert torch.equal(back["opt"]["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])
    assert back["opt"]["param_groups"] == opt.state_dict()["param_groups"]
    (tmp_path / "bad.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}")
    with pytest.raises(PrefDataError, match="bad.safetensors"):
        load_state(tmp_path / "bad.safetensors")


def test_atomic_writes_honour_the_umask_and_clear_dead_writers_temporaries(tmp_path):
    target = tmp_path / "out.json"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".out.json.{int(dead.stdout)}.abc.tmp"
    live = tmp_path / f".out.json.{os.getpid()}.def.tmp"
    other = tmp_path / f".other.json.{int(dead.stdout)}.abc.tmp"
    for path in (stale, live, other):
        path.write_text("partial")
    old = os.umask(0o022)
    try:
        with atomic_path(target) as tmp:
            tmp.write_text("{}")
    finally:
        os.umask(old)
    assert target.stat().st_mode & 0o777 == 0o644
    assert not stale.exists() and live.exists() and other.exists()
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "failed.json") as tmp:
            tmp.write_text("half")
            raise RuntimeError
    assert not list(tmp_path.glob(".failed.json.*")) and not (tmp_path / "failed.json").exists()


@pytest.mark.slow
def test_info_and_validate_refuse_a_cut_or_damaged_file(tmp_path):
    data = make_dataset(tmp_path / "d.h5", n=20).read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[:len(data) // 3])
    damaged = bytearray(data)
    damaged[len(data) // 2:len(data) // 2 + 4096] = bytes(4096)
    (tmp_path / "damaged.h5").write_bytes(bytes(damaged))
    for name in ("cut.h5", "damaged.h5"):
        info = run("prefdata", "info", name, cwd=tmp_path)
        assert info.returncode == 2 and info.stderr.count("\n") == 1 and name in info.stderr
        checked = run("prefdata", "validate", name, cwd=tmp_path)
        assert checked.returncode == 1 and "Traceback" not in checked.stderr
        assert "corrupt" in checked.stderr
