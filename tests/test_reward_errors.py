"""Bad input to reward training: a clear PrefDataError (CLI: exit 2, one line), nothing half-written."""

import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

import reward_learning as rl
from prefdata.common.errors import PrefDataError
from prefdata.format import PairTable, write_dataset
from prefdata.synthetic import SyntheticSource
from reward_learning import run as runs
from reward_learning.cli import main
from tests.conftest import WITHOUT_TORCH
from tests.test_reward_train import make_dataset

TINY = dict(hidden=16, layers=1, epochs=2, batch=32)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("data") / "ok.h5", 150, "mistake")


def broken_copy(src, dst, edit):
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


def test_dataset_without_pairs(tmp_path):
    pool = SyntheticSource().episodes(2, seed=0)
    empty = PairTable(seg=np.zeros((0, 2)), label=np.zeros((0, 2)), oracle_label=np.zeros((0, 2)),
                      corrupted=np.zeros(0), annotator=np.zeros(0))
    path = write_dataset(tmp_path / "empty.h5", pool, None, np.zeros(2, np.int64), np.zeros(2, np.int64), empty,
                         {"segment_length": 25, "env": "synthetic", "episode_length": 200, "teacher": "oracle",
                          "annotators": [], "domain": "synthetic"})
    with pytest.raises(PrefDataError, match="no labelled pairs"):
        rl.train(path, rl.TrainConfig(**TINY), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_nan_observations(data, tmp_path):
    path = broken_copy(data, tmp_path / "nan.h5", lambda f: f["pool/obs"].__setitem__((3, 1), np.nan))
    with pytest.raises(PrefDataError, match="NaN"):
        rl.train(path, rl.TrainConfig(**TINY), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_label_outside_unit_interval(data, tmp_path):
    path = broken_copy(data, tmp_path / "label.h5", lambda f: f["pairs/label"].__setitem__(0, [1.5, -0.5]))
    assert main([str(path), "--out", str(tmp_path / "run"), "--hidden", "16"]) == 2
    assert not (tmp_path / "run").exists()
    with pytest.raises(PrefDataError, match=r"\[0, 1\]"):
        rl.train(path, rl.TrainConfig(**TINY), tmp_path / "run")


def test_resume_on_a_dataset_of_other_dims(data, tmp_path):
    run = rl.train(data, rl.TrainConfig(**TINY), tmp_path / "run")
    (run / "summary.json").unlink()
    other = make_dataset(tmp_path / "o5.h5", 100, "oracle", obs_dim=5)
    with pytest.raises(PrefDataError, match="obs_dim=8.*obs_dim=5"):
        rl.train(other, rl.TrainConfig(**TINY), run, resume=True)


def test_checkpoint_of_other_dims(data, tmp_path, monkeypatch):
    other = make_dataset(tmp_path / "o5.h5", 100, "oracle", obs_dim=5)
    foreign = rl.train(other, rl.TrainConfig(**TINY), tmp_path / "foreign")
    killed = tmp_path / "killed"

    def die(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "append_metrics", die)
    with pytest.raises(KeyboardInterrupt):
        rl.train(data, rl.TrainConfig(**TINY), killed)
    monkeypatch.undo()
    shutil.copy(foreign / "checkpoint.safetensors", killed / "checkpoint.safetensors")
    with pytest.raises(PrefDataError, match="checkpoint input size 7 does not match.*10"):
        rl.train(data, rl.TrainConfig(**TINY), killed, resume=True)


def test_resume_with_other_settings(data, tmp_path):
    run = rl.train(data, rl.TrainConfig(**TINY), tmp_path / "run")
    (run / "summary.json").unlink()
    with pytest.raises(PrefDataError, match="lr differ"):
        rl.train(data, rl.TrainConfig(**{**TINY, "lr": 1e-3}), run, resume=True)


def test_unknown_mixup_option_and_other_settings(data, tmp_path, capsys):
    with pytest.raises(PrefDataError, match="unknown option 'foo'"):
        rl.TrainConfig(mixup="beta=8,foo=1")
    assert main([str(data), "--out", str(tmp_path / "run"), "--mixup", "beta=8,foo=1"]) == 2
    assert "unknown option 'foo'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
    for bad in (dict(schedule="fast"), dict(val_fraction=1.0), dict(hidden=0), dict(device="tpu")):
        with pytest.raises(PrefDataError):
            rl.TrainConfig(**bad)
    with pytest.raises(PrefDataError, match="annotator"):
        rl.train(data, rl.TrainConfig(**TINY, annotators="nobody"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_existing_folders_are_not_overwritten(data, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(PrefDataError, match="already exists"):
        rl.train(data, rl.TrainConfig(**TINY), tmp_path / "mine")
    with pytest.raises(PrefDataError, match="not a run folder"):
        rl.train(data, rl.TrainConfig(**TINY), tmp_path / "mine", force=True)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"
    with pytest.raises(PrefDataError, match="no such run folder"):
        rl.load(tmp_path / "absent")


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="checks the error on machines without a GPU")
def test_cuda_without_a_gpu(data, tmp_path):
    with pytest.raises(PrefDataError, match="no CUDA"):
        rl.train(data, rl.TrainConfig(**TINY, device="cuda"), tmp_path / "run")


@pytest.mark.slow
@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_run_agrees_with_the_cpu_run(data, tmp_path):
    """On a GPU machine: reward-train --device cuda trains, and its model predicts what the CPU run's
    does to float rounding (same pairs, batches and random draws; other kernels)."""
    import subprocess
    import sys

    shutil.copy(data, tmp_path / "data.h5")
    for device in ("cpu", "cuda"):
        subprocess.run([sys.executable, "-m", "reward_learning.cli", "data.h5", "--out", device, "--device", device,
                        "--hidden", "16", "--layers", "1", "--epochs", "2", "--batch", "32"],
                       cwd=tmp_path, check=True, capture_output=True)
    pool = SyntheticSource(episode_length=60).episodes(2, seed=5)
    cpu, cuda = (rl.load(tmp_path / d).predict(pool.obs, pool.act) for d in ("cpu", "cuda"))
    assert np.abs(cpu).max() > 0
    np.testing.assert_allclose(cuda, cpu, rtol=1e-4, atol=1e-5)


def test_cli_trains_and_a_finished_run_resumes_as_a_no_op(data, tmp_path, capsys):
    import json

    argv = [str(data), "--out", str(tmp_path / "run"), "--hidden", "16", "--layers", "1", "--epochs", "2",
            "--mixup", "beta=8", "--schedule", "mcp", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["done"] and out["run"] == str(tmp_path / "run")
    before = (tmp_path / "run" / "weights.safetensors").read_bytes()
    assert main(argv + ["--resume"]) == 0
    assert (tmp_path / "run" / "weights.safetensors").read_bytes() == before
    info = json.loads((tmp_path / "run" / "config.json").read_text())
    assert info["command"].startswith("reward-train ") and "--mixup beta=8" in info["command"]


@pytest.mark.parametrize("module, argv, said", [
    ("reward_learning.cli", ["--help"], "usage: reward-train"),
    ("reward_learning.cli", ["nope.h5", "--out", "run"], "error: nope.h5: no such file"),
    ("reward_learning.cli", ["./nope.h5", "--out", "run"], "error: nope.h5: no such file"),
    ("reward_learning.cli", ["notes.txt", "--out", "run"], "error: notes.txt: not a readable HDF5 file"),
    ("reward_learning.cli", ["nope.h5", "--out", "notes.txt"], "error: --out notes.txt is a file"),
    ("eval.cli", ["nope", "--dataset", "nope.h5"], "error: nope.h5: no such file"),
    ("reward_learning.online.cli", ["--help"], "usage: pebble-finetune"),
    ("reward_learning.online.cli", ["--out", "notes.txt"], "error: --out notes.txt is a file"),
    ("reward_learning.online.cli", ["--out", "run", "--pessimism", "-1"], "error: pessimism must be a finite number"),
])
def test_refusals_and_help_come_without_importing_pytorch(tmp_path, module, argv, said):
    """A typo gets its answer in about a second: the file, folder and setting checks run before the
    modules that import PyTorch (several seconds on a small machine) are imported."""
    (tmp_path / "notes.txt").write_text("mine")
    done = subprocess.run([sys.executable, "-c", WITHOUT_TORCH.format(module=module, argv=argv)],
                          cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    *printed, last = done.stdout.rstrip("\n").split("\n")
    code, imported = last.split()
    if argv == ["--help"]:
        assert code == "0" and said in "\n".join(printed)
    else:
        assert code == "2" and said in done.stderr and done.stderr.count("\n") == 1, done.stderr[-2000:]
    assert imported == "False"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_the_online_configs_method_names_are_the_registrys():
    from reward_learning.online.config import METHODS
    from reward_learning.online.methods import AGENT_METHODS

    assert METHODS == tuple(AGENT_METHODS)


@pytest.mark.parametrize("package", ["reward_learning", "eval"])
def test_the_names_imported_on_first_use_are_the_packages_names(package):
    import importlib

    module = importlib.import_module(package)
    assert set(module._HOME) == set(module.__all__)
    for name in module.__all__:
        assert getattr(module, name).__module__ == module._HOME[name]
    with pytest.raises(AttributeError, match="laod"):
        _ = module.laod
