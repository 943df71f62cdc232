"""A disk that fills during the write, for every command that writes: each writer runs with its output
on a small file system (a tmpfs mounted here, where the machine allows it; otherwise a file-size
limit, RLIMIT_FSIZE, which is what a full disk looks like to one process) that a filler file leaves
with a chosen number of free bytes: none, and fractions of what the command writes. Each run must

- exit non-zero with one line on stderr naming the problem (``no room to write``), no traceback;
- leave the previous output (replaced with ``--force``) byte for byte as it was;
- leave no half-written file under a final name and no temporary: the mount holds afterwards what it
  held before (a run folder killed by the full disk is the documented exception: it stays marked
  ``INCOMPLETE`` and resumes with ``--resume`` once there is room, as after a kill).

Long version (docs/reliability.md)::

    python tests/faults/full_disk.py --fills 12 --out runs/full-disk.json

The short version, one fill a writer, is ``tests/faults/test_full_disk.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa"), "PYTHONPATH": str(ROOT)}


@dataclass
class Writer:
    """A command that writes ``outputs`` (relative to the small file system, ``{D}`` in ``argv``)."""

    name: str
    argv: list[str]
    outputs: list[str]
    replaces: bool = True
    """The command takes --force and replaces a previous output atomically."""
    run_folder: bool = False
    """The output is a resumable run folder (kept INCOMPLETE when the disk fills)."""
    weights: str = ""
    """A run folder's file that a resume once there is room must give exactly as the run with room did."""
    resume: tuple[str, ...] = ("--resume",)
    """How the command continues a stopped run (a sweep: the same command again)."""
    env: tuple[tuple[str, str], ...] = ()
    """Extra environment variables ({W} and {D} filled in as in ``argv``)."""
    sweep: bool = False
    """A sweep: each cell the full disk stopped is reported on its own line (then the command's one
    error line); its folder is no run folder, and a rerun with room must finish every cell with the
    metrics of the sweep that had room."""


def writers() -> list[Writer]:
    """Every writer, on inputs ``prepare`` makes in the work folder (``{W}``)."""
    return [
        Writer("generate", ["prefdata", "generate", "--env", "synthetic", "--n", "400", "--out", "{D}/out.h5"], ["out.h5"]),
        Writer("relabel", ["prefdata", "relabel", "{W}/base.h5", "--teacher", "mistake", "--out", "{D}/out.h5"],
               ["out.h5"]),
        Writer("pairs", ["prefdata", "pairs", "--env", "cheetah", "--n", "60", "--episodes", "2", "--heldout", "1",
                         "--out", "{D}/out.h5"], ["out.h5"]),
        Writer("collect", ["prefdata", "collect", "{W}/answered.h5", "--out", "{D}/out.h5"], ["out.h5"]),
        Writer("import-ipl", ["prefdata", "import", "ipl", "{W}/base.npz", "--out", "{D}/out.h5"], ["out.h5"]),
        Writer("export-ipl", ["prefdata", "export", "{W}/base.h5", "{D}/out.npz", "--format", "ipl"], ["out.npz"]),
        Writer("export-minari", ["prefdata", "export", "{W}/base.h5", "fault/pool-v0", "--format", "minari"],
               ["minari"], env=(("MINARI_DATASETS_PATH", "{D}/minari"),)),
        Writer("reward-train", ["reward-train", "{W}/base.h5", "--out", "{D}/run", "--hidden", "32", "--layers", "1",
                                "--epochs", "3"], ["run"], run_folder=True, weights="weights.safetensors"),
        Writer("reward-eval-plots", ["reward-eval", "{W}/run", "--dataset", "{W}/base.h5", "--pairs", "50",
                                     "--plots", "{D}/plots"], ["plots"], replaces=True),
        Writer("reward-eval-policy", ["reward-eval", "policy", "--reward", "true", "--dataset", "{W}/cheetah.h5",
                                      "--out", "{D}/pol", "--steps", "60", "--eval-every", "30", "--eval-episodes", "1"],
               ["pol"], run_folder=True, weights="policy.safetensors"),
        Writer("train-policy", ["prefdata", "train-policy", "--env", "cheetah", "--steps", "1100", "--random-steps",
                                "1000", "--snapshots", "2", "--sac-hidden", "16,16", "--sac-batch", "16",
                                "--eval-episodes", "1", "--out", "{D}/sac"], ["sac"], replaces=False, run_folder=True,
               weights="snapshots/cheetah-step2000.safetensors"),  # its last snapshot (the agent file holds wall time)
        Writer("pebble-finetune", ["pebble-finetune", "--env", "walker", "--teacher", "mistake", "--steps", "2000",
                                   "--seed-steps", "500", "--unsup-steps", "500", "--interval", "250", "--queries",
                                   "10", "--feedback", "40", "--segment-length", "20", "--sac-hidden", "32,32",
                                   "--sac-batch", "64", "--reward-hidden", "32", "--reward-layers", "2",
                                   "--reward-epochs", "5", "--reset-updates", "20", "--eval-every", "1000",
                                   "--eval-episodes", "1", "--checkpoint-every", "1000", "--no-progress",
                                   "--out", "{D}/ft"], ["ft"], run_folder=True, weights="labels.h5"),
        Writer("reward-sweep", ["reward-sweep", "{W}/grid.toml", "--out", "{D}/sweep", "--workers", "1"], ["sweep"],
               replaces=False, run_folder=True, weights="results.jsonl", resume=(), sweep=True),
    ]


def toy_grid() -> str:
    """The sweep tests' toy grid (tests/test_sweep.py): one teacher, two seeds."""
    sys.path.insert(0, str(ROOT))
    from tests.test_sweep import TOY

    return TOY.format(seeds=[0, 1], teachers='["mistake"]')


def prepare(work: Path, names: set[str]) -> None:
    """The inputs the writers ``names`` read: a small synthetic dataset, its IPL export, a cheetah
    dataset, a query file with people's answers, a reward run, a toy grid."""
    def sh(*argv):
        r = subprocess.run(list(argv), cwd=work, env=ENV, capture_output=True, text=True)
        if r.returncode:
            raise RuntimeError(f"{' '.join(argv)}: {r.stderr}")

    work.mkdir(parents=True, exist_ok=True)
    sh("prefdata", "generate", "--env", "synthetic", "--n", "200", "--out", "base.h5")
    if "import-ipl" in names:
        sh("prefdata", "export", "base.h5", "base.npz", "--format", "ipl")
    if "reward-eval-policy" in names:
        sh("prefdata", "generate", "--env", "cheetah", "--n", "60", "--teacher", "oracle", "--episodes", "4",
           "--heldout", "2", "--out", "cheetah.h5")
    if "reward-eval-plots" in names:
        sh("reward-train", "base.h5", "--out", "run", "--hidden", "32", "--layers", "1", "--epochs", "2")
    if "collect" in names:
        sh("prefdata", "pairs", "--env", "cheetah", "--n", "30", "--episodes", "2", "--heldout", "1",
           "--out", "answered.h5")
        answer_all(work / "answered.h5")
    (work / "grid.toml").write_text(toy_grid())


def answer_all(path: Path) -> None:
    """Answers to every query of a query file, in the log the labelling page writes beside it."""
    from prefdata.annotate.answers import AnswerLog, annotation_dir, queries_fingerprint
    from prefdata.format import load

    with load(path) as ds:
        queries = ds.queries
        fingerprint = queries_fingerprint(queries, *ds.segment_index, ds.segment_length)
    folder = annotation_dir(path)
    folder.mkdir(parents=True, exist_ok=True)
    with AnswerLog(folder / "alice.jsonl", "alice", len(queries), fingerprint) as log:
        for q, pair in enumerate(queries):
            log.answer(q, ("left", "right", "equal")[q % 3], tuple(int(s) for s in pair))


def tree_digest(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def size_of(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


class SmallDisk:
    """A tmpfs of ``size`` bytes at a fresh folder (root only), or None where mounting is refused."""

    def __init__(self, size: int):
        self.path = Path(tempfile.mkdtemp(prefix="prefdata-disk-"))
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(self.path)],
                           capture_output=True, text=True) if os.geteuid() == 0 else None
        self.mounted = r is not None and r.returncode == 0

    def free(self) -> int:
        s = os.statvfs(self.path)
        return s.f_bavail * s.f_frsize

    def leave(self, room: int) -> None:
        """Fill the disk until ``room`` bytes are free (rounded to its blocks)."""
        filler = self.path / ".filler"
        filler.unlink(missing_ok=True)
        need = self.free() - room
        if need > 0:
            with open(filler, "wb") as f:
                with contextlib.suppress(OSError):
                    f.write(b"\0" * need)

    def close(self) -> None:
        if self.mounted:
            subprocess.run(["umount", str(self.path)], capture_output=True)
        shutil.rmtree(self.path, ignore_errors=True)


def writer_env(w: Writer, work: Path, disk: Path) -> dict[str, str]:
    return {**ENV, **{k: v.replace("{W}", str(work)).replace("{D}", str(disk)) for k, v in w.env}}


def run(w: Writer, work: Path, disk: Path, limit: int | None = None, force: bool = True) -> subprocess.CompletedProcess:
    argv = [a.replace("{W}", str(work)).replace("{D}", str(disk)) for a in w.argv]
    if force and w.replaces:
        argv.append("--force")

    def fsize():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run(argv, cwd=work, env=writer_env(w, work, disk), capture_output=True, text=True,
                          preexec_fn=fsize if limit is not None else None, timeout=600)


def check(w: Writer, r: subprocess.CompletedProcess, disk: Path, before: dict[str, str],
          reference: dict[str, str]) -> list[str]:
    """What is wrong with a run that met a full disk (an empty list when nothing is). A run that
    exits 0 (the output fitted) must have written exactly what the run with room wrote."""
    problems = []
    err = [line for line in r.stderr.strip().splitlines() if line.strip()]
    if r.returncode == 0:
        got = {k: v for k, v in tree_digest(disk).items() if k != ".filler" and k in reference}
        return [] if got == reference else ["exit 0, but the output differs from the one written with room"]
    if "Traceback" in r.stderr:
        problems.append("a traceback: " + err[-1][:200] if err else "a traceback")
    errors = [line for line in err if line.startswith("error:")]
    if w.sweep:  # the cells' lines, then the sweep's own
        cells = [line for line in err if line.lstrip().startswith("failed ")]
        if not all("no room" in line for line in cells) or len(errors) > 1 or not (cells or errors):
            problems.append(f"a cell's failure does not name the full disk: {err[-3:]}")
    elif len(errors) != 1 or "no room" not in errors[0]:
        problems.append(f"not one line naming the full disk: {err[-3:]}")
    after = {k: v for k, v in tree_digest(disk).items() if k != ".filler"}
    if w.run_folder:
        kept = {k: v for k, v in after.items() if not k.startswith(w.outputs[0] + "/")}
        new = after.keys() - before.keys()
        if kept != {k: v for k, v in before.items() if not k.startswith(w.outputs[0] + "/")}:
            problems.append("files outside the run folder changed")
        if new and not w.sweep and not (disk / w.outputs[0] / "INCOMPLETE").exists():
            problems.append("a run folder left without INCOMPLETE")
    elif after != before:
        changed = sorted(set(after) ^ set(before) | {k for k in after.keys() & before.keys() if after[k] != before[k]})
        problems.append(f"the disk's files changed: {changed[:5]}")
    return problems


def resumed_problems(w: Writer, work: Path, disk: SmallDisk, weights: bytes | None) -> list[str]:
    """A run folder the full disk stopped, resumed once there is room: it must end as the run with
    room ended, weight for weight."""
    (disk.path / ".filler").unlink(missing_ok=True)
    argv = [a.replace("{W}", str(work)).replace("{D}", str(disk.path)) for a in w.argv] + list(w.resume)
    r = subprocess.run(argv, cwd=work, env=ENV, capture_output=True, text=True, timeout=600)
    if r.returncode:
        return [f"--resume once there is room fails: {r.stderr.strip().splitlines()[-1:]}"]
    got = (disk.path / w.outputs[0] / w.weights).read_bytes()
    if w.weights.endswith(".h5"):  # a dataset: its arrays (its attributes record the command and timings)
        same = h5_arrays(got) == h5_arrays(weights)
    else:
        same = sweep_metrics(got) == sweep_metrics(weights) if w.sweep else got == weights
    if not same:
        return ["resumed once there is room, the weights differ from the run with room"]
    return []


def h5_arrays(data: bytes | None) -> dict[str, str]:
    """{path: digest} of every array of an HDF5 file given as bytes."""
    import io

    import h5py

    from prefdata.format.digest import array_digests

    with h5py.File(io.BytesIO(data or b""), "r") as f:
        return array_digests(f)


def sweep_metrics(log: bytes | None) -> dict:
    """{cell key: metrics} of a results log's finished cells (wall time and host left out)."""
    rows = [json.loads(line) for line in (log or b"").decode().splitlines() if line.strip()]
    return {r["key"]: r.get("metrics") for r in rows if r.get("status") == "done"}


def campaign(fills: int = 4, names: list[str] | None = None, progress: bool = True, empty: bool = True) -> dict:
    """Each writer against ``fills`` amounts of free room (and, with ``empty``, none at all); returns
    {writer: {...}}."""
    work = Path(tempfile.mkdtemp(prefix="prefdata-fill-"))
    report: dict = {}
    try:
        chosen = [w for w in writers() if not names or w.name in names]
        prepare(work / "in", {w.name for w in chosen})
        for w in chosen:
            disk = SmallDisk(64 << 20)
            try:
                r = run(w, work / "in", disk.path, force=False)  # the output with room: its size
                if r.returncode:
                    raise RuntimeError(f"{w.name} fails with room: {r.stderr[-500:]}")
                size = sum(size_of(disk.path / o) for o in w.outputs)
                reference = {k: v for k, v in tree_digest(disk.path).items()
                             if not w.run_folder and k.split("/")[0] in w.outputs}
                weights = (disk.path / w.outputs[0] / w.weights).read_bytes() if w.weights else None
                if not w.replaces or w.run_folder:  # a run folder is not replaced: each fill starts without it
                    for o in w.outputs:
                        target = disk.path / o
                        shutil.rmtree(target) if target.is_dir() else target.unlink()
                before = tree_digest(disk.path)
                rooms = sorted({*([0] if empty else []), *(size * k // (fills + 1) for k in range(1, fills + 1))})
                rows = []
                for room in rooms:
                    if disk.mounted:
                        disk.leave(room)
                        r = run(w, work / "in", disk.path)
                    else:
                        r = run(w, work / "in", disk.path, limit=max(room, 1))
                    problems = check(w, r, disk.path, before, reference)
                    if w.weights and r.returncode and (disk.path / w.outputs[0]).exists():
                        problems += resumed_problems(w, work / "in", disk, weights)
                    if w.run_folder:  # back to the state before the fill for the next one
                        shutil.rmtree(disk.path / w.outputs[0], ignore_errors=True)
                    rows.append({"room": room, "exit": r.returncode, "problems": problems,
                                 "stderr": r.stderr.strip().splitlines()[-1:] if r.stderr.strip() else []})
                    if progress:
                        print(f"{w.name}: room {room} of {size}: exit {r.returncode} {problems or 'ok'}",
                              file=sys.stderr, flush=True)
                bit = [row for row in rows if row["exit"] != 0 or row["problems"]]
                report[w.name] = {"output_bytes": size, "fills": len(rows), "fills_that_failed_the_write": len(bit),
                                  "survived": sum(not row["problems"] for row in bit),
                                  "how": "tmpfs" if disk.mounted else "RLIMIT_FSIZE", "rows": rows}
            finally:
                disk.close()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Every writer on a disk that fills during the write.")
    p.add_argument("--fills", type=int, default=4, help="fractions of the output's size left free (plus none)")
    p.add_argument("--writer", action="append", help="a writer by name (repeatable; default: all)")
    p.add_argument("--out", type=Path, default=None, help="write the report as JSON here")
    args = p.parse_args(argv)
    report = campaign(args.fills, args.writer)
    return print_report(report, args.out,
                        lambda name, r: f"{name:18s} {r['how']:12s} output {r['output_bytes']:9d} B  fills "
                                        f"{r['fills']:3d}  write failed {r['fills_that_failed_the_write']:3d}  "
                                        f"survived {r['survived']:3d}",
                        lambda row: f"room {row['room']}")


def print_report(report: dict, out: Path | None, line, where) -> int:
    """A campaign's report: a line per command (``line``), each failed trial under it (``where``), the
    JSON to ``out``; the exit code (1 when a trial failed)."""
    bad = 0
    for name, r in report.items():
        failed = [row for row in r["rows"] if row["problems"]]
        bad += len(failed)
        print(line(name, r))
        for row in failed:
            print(f"    {where(row)}: {row['problems']}")
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
