"""Kill -9 at random moments, for every long command, then resume: each trial starts the command (in
its own process group, so a sweep's workers die with it), kills the group at a seeded random moment
between its start and the uninterrupted run's duration, checks what the kill left, resumes (a run
folder with ``--resume``, a sweep by the same command, a dataset writer by the same command with
``--force``) and compares with the uninterrupted run. A trial fails when

- a partial output is readable as a finished one: a dataset under its final name that is not the
  uninterrupted run's, a run folder with ``summary.json`` whose weights differ, a run folder without
  ``INCOMPLETE`` and without a summary, a results log with a line that does not parse, or a cell
  recorded as done twice;
- the resume fails, or ends other than the uninterrupted run: the same dataset bytes, the same
  weights, snapshot or label arrays, the same cells' metrics (wall times and hosts aside).

Long version (docs/reliability.md)::

    python tests/faults/kills.py --kills 20 --seed 0 --out runs/faults/kills.json

The commands are those of the full-disk campaign (``tests/faults/full_disk.py``), on the same small
inputs; the short version is ``tests/faults/test_kills.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import full_disk as fd  # noqa: E402

KILLED = ("generate", "reward-train", "reward-eval-policy", "pebble-finetune", "train-policy", "reward-sweep",
          "reward-sweep-ray")


def writers() -> dict[str, fd.Writer]:
    """The long commands, as the full-disk campaign runs them, and a sweep on Ray."""
    out = {w.name: w for w in fd.writers() if w.name in KILLED}
    sweep = out["reward-sweep"]
    out["reward-sweep-ray"] = fd.Writer("reward-sweep-ray", [*sweep.argv[:-2], "--engine", "ray", "--workers", "1"],
                                        sweep.outputs, replaces=False, run_folder=True, weights=sweep.weights,
                                        resume=(), sweep=True)
    return out


def argv_of(w: fd.Writer, work: Path, out: Path) -> list[str]:
    return [a.replace("{W}", str(work)).replace("{D}", str(out)) for a in w.argv]


def start(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(argv, cwd=cwd, env=fd.ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def output_state(w: fd.Writer, out: Path) -> bytes | None:
    """What a finished output is compared by: the dataset's bytes, or the run folder's weights file."""
    target = out / w.outputs[0]
    path = target / w.weights if w.run_folder else target
    return path.read_bytes() if path.is_file() else None


def same(w: fd.Writer, a: bytes | None, b: bytes | None) -> bool:
    if a is None or b is None:
        return a is b
    if w.sweep:
        return fd.sweep_metrics(a) == fd.sweep_metrics(b)
    if w.weights.endswith(".h5"):
        return fd.h5_arrays(a) == fd.h5_arrays(b)
    if not w.run_folder:  # a dataset rerun with --force: the same contents (its command attribute aside)
        return dataset_content(a) == dataset_content(b)
    return a == b


def dataset_content(data: bytes) -> str:
    """bench.suite.content_sha256 of a dataset given as bytes: every array and attribute but the
    command line that wrote it."""
    sys.path.insert(0, str(fd.ROOT))
    from bench.suite import content_sha256

    with tempfile.NamedTemporaryFile(suffix=".h5") as f:
        f.write(data)
        f.flush()
        return content_sha256(Path(f.name))


def left_problems(w: fd.Writer, out: Path, reference: bytes) -> list[str]:
    """What the kill left, checked before the resume."""
    target = out / w.outputs[0]
    if not target.exists():
        return []
    if not w.run_folder:  # an atomic writer: nothing, or the finished file (its command names its own folder)
        return [] if same(w, target.read_bytes(), reference) else ["a dataset under its final name is not the finished one"]
    problems = []
    if w.sweep:
        log = target / "results.jsonl"
        if log.exists():
            lines = log.read_bytes().decode(errors="replace").splitlines()
            rows = []
            for i, line in enumerate(lines):
                try:
                    rows.append(json.loads(line))
                except ValueError:
                    problems.append(f"results.jsonl line {i + 1} does not parse")
            done = [r["key"] for r in rows if r.get("status") == "done"]
            if len(done) != len(set(done)):
                problems.append("a cell recorded as done twice")
            for r in rows:
                if r.get("status") == "done" and r.get("metrics") != fd.sweep_metrics(reference).get(r["key"]):
                    problems.append(f"a done cell's metrics differ: {r['key'][:12]}")
        return problems
    finished = (target / "summary.json").exists()
    if finished and not same(w, output_state(w, out), reference):
        problems.append("a run marked finished whose weights differ")
    if not finished and (target / ".prefdata-run").exists() and not (target / "INCOMPLETE").exists():
        problems.append("a run folder without INCOMPLETE and without a summary")
    return problems


def resume(w: fd.Writer, work: Path, out: Path) -> subprocess.CompletedProcess:
    extra = list(w.resume) if w.run_folder else ["--force"]
    target = out / w.outputs[0]
    if w.run_folder and not w.sweep and not (target / ".prefdata-run").exists():
        extra = []  # killed before its folder existed: the same command starts it
        shutil.rmtree(target, ignore_errors=True)
    if not w.run_folder and not target.exists():
        extra = []
    return subprocess.run(argv_of(w, work, out) + extra, cwd=work, env=fd.ENV, capture_output=True, text=True,
                          timeout=900)


def campaign(kills: int = 20, seed: int = 0, names: list[str] | None = None, progress: bool = True) -> dict:
    root = Path(tempfile.mkdtemp(prefix="prefdata-kills-"))
    report: dict = {}
    try:
        chosen = [w for name, w in writers().items() if not names or name in names]
        fd.prepare(root / "in", {w.name for w in chosen})
        work = root / "in"
        for w in chosen:
            ref_out = root / f"ref-{w.name}"
            ref_out.mkdir()
            t0 = time.perf_counter()
            r = subprocess.run(argv_of(w, work, ref_out), cwd=work, env=fd.ENV, capture_output=True, text=True,
                               timeout=900)
            duration = time.perf_counter() - t0
            if r.returncode:
                raise RuntimeError(f"{w.name} fails uninterrupted: {r.stderr[-500:]}")
            reference = output_state(w, ref_out)
            rng = np.random.default_rng([seed, KILLED.index(w.name)])
            rows = []
            for i in range(kills):
                out = root / f"{w.name}-{i}"
                out.mkdir()
                delay = float(rng.uniform(0.02, 0.98)) * duration
                p = start(argv_of(w, work, out), work)
                try:
                    p.wait(timeout=delay)
                    finished_first = True
                except subprocess.TimeoutExpired:
                    finished_first = False
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
                problems = left_problems(w, out, reference)
                r = resume(w, work, out)
                if r.returncode:
                    problems.append(f"the resume fails: {r.stderr.strip().splitlines()[-1:]}")
                elif not same(w, output_state(w, out), reference):
                    problems.append("the resumed run ends other than the uninterrupted one")
                rows.append({"delay_s": round(delay, 2), "finished_before_the_kill": finished_first,
                             "problems": problems})
                if progress:
                    print(f"{w.name}: kill {i + 1}/{kills} at {delay:.1f} s of {duration:.1f}: {problems or 'ok'}",
                          file=sys.stderr, flush=True)
                shutil.rmtree(out, ignore_errors=True)
            killed = [row for row in rows if not row["finished_before_the_kill"]]
            report[w.name] = {"duration_s": round(duration, 1), "kills": len(killed),
                              "survived": sum(not row["problems"] for row in killed), "rows": rows}
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="kill -9 every long command at random moments, resume, compare.")
    p.add_argument("--kills", type=int, default=20, help="trials per command")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--command", action="append", choices=KILLED, help="a command (repeatable; default: all)")
    p.add_argument("--out", type=Path, default=None, help="write the report as JSON here")
    args = p.parse_args(argv)
    report = campaign(args.kills, args.seed, args.command)
    return fd.print_report(report, args.out,
                           lambda name, r: f"{name:18s} uninterrupted {r['duration_s']:6.1f} s  kills {r['kills']:3d}  "
                                           f"survived {r['survived']:3d}",
                           lambda row: f"at {row['delay_s']} s")


if __name__ == "__main__":
    sys.exit(main())
