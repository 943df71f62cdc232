"""Links and special files, run through the console scripts as a user (or an attacker) runs them:
no link leads a command out of a run folder or a dataset, only regular files or absent paths are
ever replaced, a FIFO never blocks a command, and two writers of one new output never both win.

Every refusal exits 2 with one line on stderr and no traceback, and leaves the working folder and
the folder outside it (which the links point into) exactly as they were. The snapshot here reads
the folders without following links, so a FIFO is never opened and a link is compared by target.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import make_dataset
from test_bad_inputs import ROOT, command

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "osmesa", "OMP_NUM_THREADS": "1"}
VICTIM = "precious\n"


def snapshot(folder: Path) -> dict[str, tuple]:
    """Every entry below ``folder``: a link by its target, a regular file by its bytes, size and
    modification time, anything else by its kind and time. No link is followed, no FIFO opened."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        if stat.S_ISLNK(st.st_mode):
            out[str(p.relative_to(folder))] = ("link", os.readlink(p))
        elif stat.S_ISREG(st.st_mode):
            out[str(p.relative_to(folder))] = (st.st_mtime_ns, st.st_size, hashlib.sha256(p.read_bytes()).hexdigest())
        else:
            out[str(p.relative_to(folder))] = (stat.S_IFMT(st.st_mode), st.st_mtime_ns)
    return out


def run(work: Path, script: str, *argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(command(script) + list(argv), cwd=work, check=False, capture_output=True, text=True,
                          env=ENV, timeout=timeout)


def refused(work: Path, script: str, *argv: str, code: int = 2) -> str:
    """Run a bad command; check the refusal rules (in the working folder and the outside one) and
    return its one stderr line. A FIFO that blocked the command fails the test by the timeout."""
    before = snapshot(work.parent)
    proc = run(work, script, *argv)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    if code == 2:
        assert len(lines) == 1, proc.stderr
    assert snapshot(work.parent) == before, "the refused command created or changed files"
    assert (work.parent / "outside" / "victim.txt").read_text() == VICTIM
    return lines[0] if code == 2 else proc.stderr


def _run_folder(path: Path, kind: str, files: tuple[str, ...], config: dict | None = None) -> None:
    from prefdata.common.runfolder import RunFolder

    folder = RunFolder(path, kind, files)
    folder.create("not finished")
    if config is not None:
        (path / "config.json").write_text(json.dumps(config) + "\n")


def _link(path: Path, target: str) -> None:
    path.unlink(missing_ok=True)
    path.symlink_to(target)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("links")
    work, outside = base / "work", base / "outside"
    work.mkdir()
    outside.mkdir()
    (outside / "victim.txt").write_text(VICTIM)
    make_dataset(work / "d.h5", n=40, heldout=2, episodes=3)
    make_dataset(outside / "other.h5", n=40, heldout=2, episodes=3, seed=1)
    with h5py.File(work / "d.h5", "r") as f:
        obs = f["pool/obs"][()]
    raw = outside / "raw.bin"
    raw.write_bytes(obs.tobytes())

    shutil.copyfile(work / "d.h5", work / "ext_link.h5")
    with h5py.File(work / "ext_link.h5", "r+") as f:
        del f["pool/obs"]
        f["pool/obs"] = h5py.ExternalLink("../outside/other.h5", "/pool/obs")
    shutil.copyfile(work / "d.h5", work / "ext_storage.h5")
    with h5py.File(work / "ext_storage.h5", "r+") as f:
        del f["pool/obs"]
        f["pool"].create_dataset("obs", shape=obs.shape, dtype=obs.dtype, external=[(str(raw), 0, obs.nbytes)])
    shutil.copyfile(work / "d.h5", work / "virtual.h5")
    with h5py.File(work / "virtual.h5", "r+") as f:
        del f["pool/obs"]
        layout = h5py.VirtualLayout(shape=obs.shape, dtype=obs.dtype)
        layout[:] = h5py.VirtualSource("../outside/other.h5", "pool/obs", shape=obs.shape)
        f["pool"].create_virtual_dataset("obs", layout)

    os.mkfifo(work / "fifo.h5")
    os.mkfifo(work / "fifo.npz")
    os.mknod(work / "null.h5", 0o600 | stat.S_IFCHR, os.makedev(1, 3))  # a /dev/null of the test's own
    (work / "to-victim.h5").symlink_to("../outside/victim.txt")
    (work / "folder").mkdir()

    from prefdata.importers import export_dataset

    export_dataset(str(work / "d.h5"), "ipl", str(work / "prefs.npz"))
    return work


# ------------------------------------------------------------------ datasets: links out, FIFOs

DATASETS = [
    (("info", "ext_link.h5"), "/pool/obs is an external link to ../outside/other.h5:/pool/obs"),
    (("info", "ext_storage.h5"), "/pool/obs keeps its data in the external file"),
    (("info", "virtual.h5"), "/pool/obs is a virtual dataset mapping '../outside/other.h5'"),
    (("export", "ext_link.h5", "--format", "ipl", "x.npz"), "external link"),
    (("export", "ext_storage.h5", "--format", "ipl", "x.npz"), "external file"),
    (("relabel", "ext_link.h5", "--teacher", "oracle", "--out", "x.h5"), "external link"),
    (("info", "fifo.h5"), "fifo.h5 is a FIFO (named pipe), not a regular file"),
    (("validate", "fifo.h5"), "fifo.h5 is a FIFO (named pipe), not a regular file"),
    (("info", "null.h5"), "null.h5 is a character device, not a regular file"),
    (("import", "ipl", "fifo.npz", "--out", "x.h5"), "fifo.npz is a FIFO (named pipe)"),
]


@pytest.mark.parametrize("argv,needle", DATASETS, ids=[" ".join(a) for a, _ in DATASETS])
def test_datasets_are_read_without_leaving_the_file(work, argv, needle):
    assert needle in refused(work, "prefdata", *argv)


@pytest.mark.parametrize("name,needle", [("ext_link.h5", "external link"), ("ext_storage.h5", "external file"),
                                         ("virtual.h5", "virtual dataset")])
def test_validate_names_data_kept_outside_the_file(work, name, needle):
    """validate lists the link as the file's problem (exit 1, its code for an invalid file)."""
    assert needle in refused(work, "prefdata", "validate", name, code=1)


# ------------------------------------------------------------------ outputs: only regular files are replaced

GEN = ("generate", "--env", "synthetic", "--n", "20", "--episodes", "2", "--heldout", "1")
OUTPUTS = [
    (GEN + ("--out", "fifo.h5", "--force"), "fifo.h5 is a FIFO (named pipe); only a regular file or a new path"),
    (GEN + ("--out", "null.h5", "--force"), "null.h5 is a character device"),
    (GEN + ("--out", "to-victim.h5", "--force"), "to-victim.h5 is a symbolic link to ../outside/victim.txt"),
    (GEN + ("--out", "fifo.h5"), "is a FIFO"),
    (GEN + ("--out", "new/"), "ends with '/', which names a folder"),
    (GEN + ("--out", "x" * 300 + ".h5"), "bytes; this file system allows"),
    (("import", "ipl", "prefs.npz", "--out", "fifo.h5"), "is a FIFO"),
    (("import", "ipl", "prefs.npz", "--out", "null.h5", "--force"), "is a character device"),
    (("export", "d.h5", "--format", "ipl", "fifo.npz", "--force"), "is a FIFO"),
    (("export", "d.h5", "--format", "ipl", "fifo.npz"), "is a FIFO"),
    (("relabel", "d.h5", "--teacher", "oracle", "--out", "to-victim.h5", "--force"), "is a symbolic link"),
    (("train-policy", "--env", "walker", "--out", "y" * 300), "bytes; this file system allows"),
]


@pytest.mark.parametrize("argv,needle", OUTPUTS, ids=[" ".join(a)[:80] for a, _ in OUTPUTS])
def test_outputs_replace_only_regular_files(work, argv, needle):
    assert needle in refused(work, "prefdata", *argv)


def test_two_writers_of_one_new_output(work):
    """Two ``prefdata generate`` to one new --out at once, without --force: one writes it, the
    other is refused with one line (an exclusive create), never a silent overwrite."""
    argv = ("generate", "--env", "synthetic", "--n", "600000", "--episodes", "40", "--heldout", "1", "--out", "race.h5")
    procs = [subprocess.Popen(command("prefdata") + [*argv, "--seed", str(seed)], cwd=work, env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for seed in (1, 2)]
    results = [(p.wait(timeout=300), p.stdout.read(), p.stderr.read()) for p in procs]
    try:
        codes = sorted(code for code, _, _ in results)
        assert codes == [0, 2], results
        _, _, err = next(r for r in results if r[0] == 2)
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert "created by another process" in lines[0] or "already exists" in lines[0], err
        winner = next(r for r in results if r[0] == 0)
        seed = 1 if results[0][0] == 0 else 2
        with h5py.File(work / "race.h5", "r") as f:
            assert int(f.attrs["seed"]) == seed, (winner, dict(f.attrs))
        assert not list(work.glob(".race.h5.*.tmp"))
    finally:
        (work / "race.h5").unlink(missing_ok=True)


# ------------------------------------------------------------------ run folders: no link followed out

TP_FILES = ("config.json", "train.log", "snapshots.json", "snapshots", "random_baseline.json",
            "checkpoint.safetensors", "checkpoint.pt")


def test_train_policy_resume_through_a_linked_log(work):
    run_dir = work / "tp-log"
    _run_folder(run_dir, "train-policy", TP_FILES, {"env": "walker"})
    _link(run_dir / "train.log", "../../outside/victim.txt")
    try:
        line = refused(work, "prefdata", "train-policy", "--env", "walker", "--out", "tp-log", "--resume")
        assert "tp-log/train.log is a symbolic link to ../../outside/victim.txt" in line
    finally:
        shutil.rmtree(run_dir)


def test_train_policy_resume_of_a_finished_run_with_a_damaged_checkpoint(work):
    """The summary of a finished run is not dropped before its checkpoint is found damaged."""
    run_dir = work / "tp-damaged"
    _run_folder(run_dir, "train-policy", TP_FILES, {"env": "walker"})
    (run_dir / "summary.json").write_text('{"done": true}\n')
    (run_dir / "INCOMPLETE").unlink()
    (run_dir / "checkpoint.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{\"a\": 1")
    try:
        line = refused(work, "prefdata", "train-policy", "--env", "walker", "--out", "tp-damaged", "--resume")
        assert "checkpoint.safetensors: damaged checkpoint" in line
    finally:
        shutil.rmtree(run_dir)


RT_FILES = ("config.json", "metrics.jsonl", "checkpoint.safetensors", "weights.safetensors")
FT_FILES = ("config.json", "curve.csv", "curve.png", "labels.h5", "reward", "checkpoint.safetensors", "checkpoint.pt",
            "log.txt")
# (script, kind, files, the entry made a link, argv)
LINKED = [
    ("reward-train", "reward-train", RT_FILES, "metrics.jsonl", ("d.h5", "--out", "rt", "--resume", "--epochs", "1")),
    ("reward-train", "reward-train", RT_FILES, "INCOMPLETE", ("d.h5", "--out", "rt", "--resume", "--epochs", "1")),
    ("reward-train", "reward-train", RT_FILES, ".prefdata-run", ("d.h5", "--out", "rt", "--resume", "--epochs", "1")),
    ("pebble-finetune", "pebble-finetune", FT_FILES, "log.txt", ("--env", "walker", "--out", "rt", "--resume")),
    ("pebble-finetune", "pebble-finetune", FT_FILES, "INCOMPLETE", ("--env", "walker", "--out", "rt", "--resume")),
]


@pytest.mark.slow
@pytest.mark.parametrize("script,kind,files,entry,argv", LINKED, ids=[f"{s} {e}" for s, _, _, e, _ in LINKED])
def test_resume_never_writes_through_a_link(work, script, kind, files, entry, argv):
    run_dir = work / "rt"
    _run_folder(run_dir, kind, files, {})
    (run_dir / "metrics.jsonl").write_text("")
    _link(run_dir / entry, "../../outside/victim.txt")
    try:
        line = refused(work, script, *argv)
        assert f"rt/{entry} is a symbolic link to ../../outside/victim.txt" in line
    finally:
        shutil.rmtree(run_dir)


@pytest.mark.slow
@pytest.mark.parametrize("script,argv", [("reward-train", ("d.h5", "--out", "linked-run", "--force")),
                                         ("pebble-finetune", ("--env", "walker", "--out", "linked-run", "--force"))])
def test_force_on_a_link_to_a_run_folder(work, script, argv):
    kind, files = (("reward-train", RT_FILES) if script == "reward-train" else ("pebble-finetune", FT_FILES))
    _run_folder(work / "real-run", kind, files, {})
    (work / "linked-run").symlink_to("real-run")
    try:
        line = refused(work, script, *argv)
        assert "linked-run is a symbolic link to real-run; --force replaces only a real run folder" in line
    finally:
        (work / "linked-run").unlink()
        shutil.rmtree(work / "real-run")


@pytest.mark.slow
def test_reward_eval_reads_no_link_out_of_a_run(work):
    """A finished reward run whose config.json is a link to a file outside is refused by name."""
    run_dir = work / "linked-config"
    _run_folder(run_dir, "reward-train", RT_FILES)
    (run_dir / "summary.json").write_text('{"done": true}\n')
    (run_dir / "weights.safetensors").write_bytes(b"")
    (outside := work.parent / "outside" / "config.json").write_text("{}\n")
    _link(run_dir / "config.json", "../../outside/config.json")
    try:
        line = refused(work, "reward-eval", "linked-config", "--dataset", "d.h5")
        assert "linked-config/config.json is a symbolic link to ../../outside/config.json" in line
    finally:
        shutil.rmtree(run_dir)
        outside.unlink()


@pytest.mark.slow
@pytest.mark.parametrize("script,argv", [("reward-train", ("fifo.h5", "--out", "run")),
                                         ("reward-eval", ("run", "--dataset", "fifo.h5"))])
def test_a_fifo_dataset_does_not_hang_the_trainers(work, script, argv):
    assert "fifo.h5 is a FIFO (named pipe), not a regular file" in refused(work, script, *argv)


def test_runfolder_helpers_never_write_through_links(tmp_path):
    """The append and read helpers the commands use for logs and metrics refuse a link or a FIFO."""
    from prefdata import PrefDataError
    from prefdata.common.runfolder import RunFolder

    victim = tmp_path / "victim.txt"
    victim.write_text(VICTIM)
    folder = RunFolder(tmp_path / "run", "reward-train", RT_FILES)
    folder.create("not finished")
    folder.append("metrics.jsonl", "{}\n")
    assert folder.read_text("metrics.jsonl") == "{}\n"
    (folder / "metrics.jsonl").unlink()
    (folder / "metrics.jsonl").symlink_to(victim)
    with pytest.raises(PrefDataError, match="is a symbolic link"):
        folder.append("metrics.jsonl", "{}\n")
    with pytest.raises(PrefDataError, match="is a symbolic link"):
        folder.read_text("metrics.jsonl")
    _link(folder / "INCOMPLETE", str(victim))
    with pytest.raises(PrefDataError, match="is a symbolic link"):
        folder.mark_incomplete("again")
    (folder / "metrics.jsonl").unlink()
    os.mkfifo(folder / "metrics.jsonl")
    with pytest.raises(PrefDataError, match="FIFO"):
        folder.append("metrics.jsonl", "{}\n")
    assert victim.read_text() == VICTIM
    assert np.array_equal(sorted(p.name for p in tmp_path.iterdir()), ["run", "victim.txt"])
