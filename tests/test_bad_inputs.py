"""Every bad input, run through the console scripts as a user runs them: a subprocess in a working
folder, relative paths. Each must exit 2 with exactly one line on stderr naming the problem, no
traceback, and leave every file and folder as it was (names, sizes, bytes, modification times).

The inputs are built once for the module: a small synthetic dataset, copies of it with one part
damaged, an imported dataset without true rewards, and a few stray files.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import make_dataset

ROOT = Path(__file__).resolve().parents[1]
MODULES = {"prefdata": "prefdata.cli", "reward-train": "reward_learning.cli", "reward-eval": "eval.cli",
           "reward-sweep": "bench.cli", "pebble-finetune": "reward_learning.online.cli"}
BIG_SEED = str(2**64)


def command(script: str) -> list[str]:
    """The installed console script beside this interpreter, else its module (same code, same argv)."""
    installed = Path(sys.executable).with_name(script)
    return [str(installed)] if installed.exists() else [sys.executable, "-m", MODULES[script]]


def _rewrite(path: Path, key: str, value: np.ndarray) -> None:
    with h5py.File(path, "r+") as f:
        del f[key]
        f[key] = value


def _damaged(folder: Path, name: str, key: str, change) -> None:
    path = folder / name
    shutil.copyfile(folder / "d.h5", path)
    with h5py.File(path, "r") as f:
        value = f[key][()]
    _rewrite(path, key, change(value))


def _set(index, value):
    def change(a):
        a = a.copy()
        a[index] = value
        return a
    return change


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("bad-inputs")
    make_dataset(folder / "d.h5", n=60, heldout=2, episodes=3)
    with h5py.File(folder / "d.h5", "r") as f:
        n_seg, T = len(f["segments/episode"]), int(f.attrs["episode_length"])
        H = int(f.attrs["segment_length"])
    _damaged(folder, "neg_seg.h5", "pairs/seg", _set((0, 0), -1))
    _damaged(folder, "seg_past.h5", "pairs/seg", _set((3, 1), n_seg))
    _damaged(folder, "ep_past.h5", "segments/episode", _set(2, 99))
    _damaged(folder, "start_past.h5", "segments/start", _set(1, T - H + 1))
    _damaged(folder, "offsets.h5", "pool/offsets", _set(1, 0))
    _damaged(folder, "nan_pool.h5", "pool/obs", _set((5, 0), np.nan))
    _damaged(folder, "inf_heldout.h5", "heldout/reward", _set(3, np.inf))
    _damaged(folder, "string_label.h5", "pairs/label", lambda a: a.astype("S8"))
    _damaged(folder, "equal.h5", "pairs/label", lambda a: np.full_like(a, 0.5))
    shutil.copyfile(folder / "d.h5", folder / "obs_dim.h5")
    with h5py.File(folder / "obs_dim.h5", "r+") as f:
        f.attrs["obs_dim"] = int(f.attrs["obs_dim"]) + 1
    shutil.copyfile(folder / "d.h5", folder / "twins.h5")
    with h5py.File(folder / "twins.h5", "r+") as f:
        f.attrs["annotators"] = json.dumps([{"id": 0, "name": "alice"}, {"id": 1, "name": "alice"}])
    _rewrite(folder / "twins.h5", "pairs/annotator", np.arange(60, dtype=np.int32) % 2)

    from prefdata.importers import export_dataset, import_dataset
    from prefdata.importers.interface import ImportConfig

    export_dataset(str(folder / "d.h5"), "ipl", str(folder / "prefs.npz"))
    import_dataset("ipl", [str(folder / "prefs.npz")], str(folder / "ipl.h5"), ImportConfig())
    empty = np.zeros((0, H, 3), np.float32)
    np.savez(folder / "empty.npz", obs_1=empty, obs_2=empty, action_1=empty, action_2=empty, label=np.zeros(0))
    (folder / "notes.txt").write_text("not a dataset\n")
    (folder / "results.jsonl").write_text(json.dumps({"method": "none", "env": "synthetic", "teacher": "oracle",
                                                      "seed": 0}) + "\n")
    (folder / "folder").mkdir()
    (folder / "policy-run").mkdir()
    (folder / "policy-run" / "config.json").write_text("{}\n")
    return folder


def snapshot(folder: Path) -> dict[str, tuple]:
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.stat()
        out[str(p.relative_to(folder))] = ((st.st_mtime_ns, st.st_size, hashlib.sha256(p.read_bytes()).hexdigest())
                                           if p.is_file() else ("dir", st.st_mtime_ns))
    return out


def refused(work: Path, script: str, *argv: str) -> str:
    """Run a bad command; check the refusal rules and return its one stderr line."""
    before = snapshot(work)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "osmesa", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(command(script) + list(argv), cwd=work, check=False, capture_output=True, text=True, env=env,
                          timeout=300)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert snapshot(work) == before, "the refused command created or changed files"
    return lines[0]


GEN = ("generate", "--env", "synthetic", "--n", "20", "--episodes", "2", "--heldout", "1")

# (argv of `prefdata`, text the one stderr line must contain)
PREFDATA = [
    (GEN + ("--out", "folder"), "folder is a directory"),
    (GEN + ("--out", "notes.txt/x.h5"), "notes.txt is a file, not a folder"),
    (GEN + ("--out", "d.h5"), "already exists"),
    (GEN + ("--out", ""), "empty path"),
    (("generate", "--env", "synthetic", "--n", "1000000000000", "--out", "big.h5"), "GB of memory"),
    (("generate", "--env", "synthetic", "--heldout", "100000000", "--out", "big.h5"), "GB of memory"),
    (GEN + ("--seed", BIG_SEED, "--out", "x.h5"), "a seed must lie in"),
    (GEN + ("--annotator", "alice:oracle", "--annotator", "alice:mistake", "--out", "x.h5"), "'alice' is given twice"),
    (GEN + ("--n", "0", "--out", "x.h5"), "must be >= 1"),
    (("relabel", "ipl.h5", "--teacher", "oracle", "--out", "x.h5"), "no true rewards"),
    (("relabel", "d.h5", "--teacher", "oracle", "--out", "folder"), "folder is a directory"),
    (("relabel", "neg_seg.h5", "--teacher", "oracle", "--out", "x.h5"), "/pairs/seg row 0"),
    (("import", "ipl", "notes.txt", "--out", "x.h5"), "not a zip archive"),
    (("import", "ipl", "d.h5", "--out", "x.h5"), "an HDF5 file"),
    (("import", "ipl", "empty.npz", "--out", "x.h5"), "0 pairs"),
    (("import", "ipl", "prefs.npz", "--out", "folder"), "folder is a directory"),
    (("export", "d.h5", "--format", "ipl", "folder"), "folder is a directory"),
    (("export", "d.h5", "--format", "ipl", "notes.txt/x.npz"), "notes.txt is a file"),
    (("export", "nan_pool.h5", "--format", "ipl", "x.npz"), "nan_pool.h5: /pool (the pool): obs contains NaN"),
    (("collect", "d.h5", "--out", "folder"), "folder is a directory"),
    (("pairs", "--env", "synthetic", "--out", "q.h5"), "record no physics"),
    (("pairs", "--env", "walker", "--out", "folder"), "folder is a directory"),
    (("info", "neg_seg.h5"), "/pairs/seg row 0 is [-1,"),
    (("info", "seg_past.h5"), "/pairs/seg row 3"),
    (("info", "ep_past.h5"), "/segments/episode row 2 is 99"),
    (("info", "start_past.h5"), "/segments row 1"),
    (("info", "offsets.h5"), "/pool (the pool): offsets must strictly increase"),
    (("info", "obs_dim.h5"), "attribute obs_dim"),
    (("info", "string_label.h5"), "/pairs/label holds"),
    (("info", "inf_heldout.h5"), "inf_heldout.h5: /heldout (the held-out episodes): reward contains NaN or inf"),
    (("info", ""), "empty string"),
    (("info", "missing.h5"), "no such file"),
    (("info", "folder"), "is a directory"),
    (("validate", "folder"), "is a directory"),
    (("info", "notes.txt"), "not a readable HDF5 file"),
    (("train-policy", "--env", "walker", "--out", "notes.txt"), "notes.txt is a file"),
    (("train-policy", "--env", "walker", "--out", "policy-run"), "pass --resume"),
    (("train-policy", "--env", "walker", "--out", "folder", "--resume"), "holds no train-policy run"),
    (("annotate", "d.h5", "--annotator", "bad name!"), "annotator"),
    (("generate", "--env", "", "--n", "20", "--out", "x.h5"), "--env is empty"),
    (GEN + ("--teacher", "mistake,eps=0.2,eps_mistake=0.3", "--out", "x.h5"), "eps and eps_mistake both set"),
    (GEN + ("--teacher", "gap,eps=0.2,eps_noise=0.3", "--out", "x.h5"), "eps and eps_noise both set"),
    (GEN + ("--teacher", "mistake,eps_noise=0.3", "--out", "x.h5"), "eps_noise is the rate of the gap"),
]


@pytest.mark.parametrize("argv,needle", PREFDATA, ids=[" ".join(a) for a, _ in PREFDATA])
def test_prefdata_refuses(work, argv, needle):
    assert needle in refused(work, "prefdata", *argv)


# The other console scripts load torch (seconds per run), hence slow.
TRAINERS = [
    ("reward-train", ("d.h5", "--out", "notes.txt"), "notes.txt is a file"),
    ("reward-train", ("d.h5", "--out", "notes.txt/run"), "notes.txt is a file, not a folder"),
    ("reward-train", ("neg_seg.h5", "--out", "run"), "/pairs/seg row 0"),
    ("reward-train", ("obs_dim.h5", "--out", "run"), "attribute obs_dim"),
    ("reward-train", ("equal.h5", "--out", "run"), "'equal'"),
    ("reward-train", ("twins.h5", "--annotators", "alice", "--out", "run"), "numeric id"),
    ("reward-train", ("d.h5", "--seed", BIG_SEED, "--out", "run"), "a seed must lie in"),
    ("reward-train", ("d.h5", "--lr", "nan", "--out", "run"), "finite"),
    ("reward-eval", ("run", "--dataset", "d.h5", "--plots", "notes.txt"), "--plots notes.txt is a file"),
    ("reward-eval", ("run", "--dataset", "d.h5", "--pairs", "1000000000000"), "GB of memory"),
    ("reward-eval", ("compare", "--results", "results.jsonl", "--baseline", "foo"), "no run has this method"),
    ("reward-eval", ("compare", "--results", "results.jsonl", "--plots", "notes.txt"), "notes.txt is a file"),
    ("pebble-finetune", ("--out", "notes.txt"), "notes.txt is a file"),
    ("pebble-finetune", ("--out", "run", "--seed", BIG_SEED), "a seed must lie in"),
    ("pebble-finetune", ("--out", "run", "--method", "rune"), "--method is now --agent-method (--agent-method rune"),
    ("pebble-finetune", ("--method", "mrn"), "--method is now --agent-method"),
    ("reward-sweep", ("missing.toml",), "missing.toml"),
    ("reward-sweep", ("missing.toml", "--drain-after", "2x"), "expected a duration such as 90m"),
    ("reward-sweep", ("missing.toml", "--drain-after", "-5m"), "--drain-after"),
    ("reward-train", ("d.h5", "--method", "sce,alpha=0,beta=0", "--out", "run"), "alpha and beta are both 0"),
    ("reward-train", ("d.h5", "--device", "cuda:abc", "--out", "run"), "is not a device"),
    ("reward-train", ("d.h5", "--method", "gce", "--surf", "auto", "--out", "run"), "--method only"),
]


@pytest.mark.slow
@pytest.mark.parametrize("script,argv,needle", TRAINERS, ids=[f"{s} {' '.join(a)}" for s, a, _ in TRAINERS])
def test_trainers_refuse(work, script, argv, needle):
    assert needle in refused(work, script, *argv)


def test_validate_lists_a_string_typed_label_without_a_traceback(work):
    proc = subprocess.run(command("prefdata") + ["validate", "string_label.h5"], cwd=work, check=False, capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "/pairs/label holds" in proc.stderr


def test_a_closed_pipe_is_not_an_error(work):
    """``prefdata info d.h5 | head``: the reader leaves early; the command ends quietly."""
    proc = subprocess.Popen(command("prefdata") + ["info", "d.h5", "--attrs"], cwd=work, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(ROOT)})
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and err == ""


@pytest.mark.slow
def test_version_and_a_closing_example_on_every_command(work):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for script, sub in [("prefdata", []), ("prefdata", ["generate"]), ("prefdata", ["info"]),
                        ("prefdata", ["annotate"]), ("prefdata", ["train-policy"])]:
        out = subprocess.run(command(script) + sub + ["--help"], cwd=work, check=False, capture_output=True, text=True, env=env)
        assert out.returncode == 0 and "(default: None)" not in out.stdout and "(default: False)" not in out.stdout
        if sub:
            assert out.stdout.rstrip().splitlines()[-2] == "example:", out.stdout
    version = subprocess.run(command("prefdata") + ["--version"], check=False, capture_output=True, text=True, env=env)
    assert version.returncode == 0 and "0." in version.stdout


@pytest.mark.slow
@pytest.mark.parametrize("script,sub", [("reward-train", []), ("reward-eval", []), ("reward-eval", ["compare"]),
                                        ("reward-sweep", []), ("reward-sweep", ["status"]), ("pebble-finetune", [])])
def test_torch_commands_have_version_and_example(work, script, sub):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(command(script) + sub + ["--help"], cwd=work, check=False, capture_output=True, text=True, env=env)
    assert out.returncode == 0 and "(default: None)" not in out.stdout and "(default: False)" not in out.stdout
    assert out.stdout.rstrip().splitlines()[-2] == "example:", out.stdout
    assert f"{script} " in out.stdout.rstrip().splitlines()[-1]
    version = subprocess.run(command(script) + sub + ["--version"], check=False, capture_output=True, text=True, env=env)
    assert version.returncode == 0 and "(prefdata) 0." in version.stdout


def test_python_api_refusals(work):
    import prefdata
    from prefdata import PrefDataError

    with pytest.raises(PrefDataError, match="empty string"):
        prefdata.load("")
    with pytest.raises(PrefDataError, match=r"/pairs/seg row 0"):
        prefdata.load(work / "neg_seg.h5")
    ds = prefdata.load(work / "d.h5")
    with pytest.raises(PrefDataError, match="must be integers"):
        ds.pair_arrays("abc")
    with pytest.raises(PrefDataError, match="must be integers"):
        ds.pair_arrays([0.7])
    assert len(ds.pair_arrays([])["seg"]) == 0
    ds.close()
    with pytest.raises(PrefDataError, match="closed"):
        len(ds)
