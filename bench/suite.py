"""``reward-bench SUITE --learner SPEC --out DIR``: a reward learner, built in or installed from
outside (``prefdata.common.plugins``), scored against the committed baselines in one command.

A suite is a part of a committed robustness grid (its datasets, members, schedule and evaluation)
with its log of finished cells. ``reward-bench`` writes the suite's grid with the learner on the
``learner`` axis into DIR, regenerates each dataset from its recipe and checks the file against the
suite's committed sha256 of its contents for this kind of machine before any training (a dataset that differs is an
error naming the file), runs the learner's cells with ``reward-sweep``'s machinery (resumable: the
same command continues), and pairs each cell by task, corruption and seed with the committed cells of
every baseline learner: the paired difference of each headline metric, its 95% bootstrap interval,
Wilcoxon's p and Holm's correction across the whole table. When the learner is itself among the
committed ones, the report says how closely its cells reproduce them.

Suites (``SUITES``):
- ``quick``: walker, 3 x 64 members, 100 labels, the mistake and gap corruptions at 0.2, seeds 0-2:
  six cells (the first six seeds of ``datasets/grids/robustness-walker.toml``'s cells of the two).
- ``paper``: the 3 x 256 robustness grids (walker and door-open, mistake and adversarial at 0.2,
  10 seeds), ``datasets/grids/robustness-256-{walker,door-open}.toml``.
- ``policy``: the policy check's grid (``datasets/grids/policy-check-walker.toml``: walker, 3 x 256,
  100 mistake labels at 0.2, 10 seeds, each cell also training IQL on its reward); its report pairs
  the policy score (``policy_score_last3``) beside the offline metrics, against the committed
  learners and the true-reward, zero-reward and oracle references.

The suites' grids, logs and dataset hashes live in the repository (``datasets/``, ``docs/results/``):
``reward-bench`` runs from a checkout.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from prefdata.common.errors import PrefDataError

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("spearman_episode", "accuracy_oracle", "ece")
"""What a suite's report compares (the headline metrics, eval.registry), plus every plug-in metric."""
TOLERANCE = 0.01
"""How far (absolute) a learner's cell may lie from its committed cell in a metric on [0, 1] and still
reproduce it where the two ran on different or unrecorded CPUs: another CPU's kernels give other last
bits, which training carries into the metrics (0.0018 at most over the quick suite's six PEBBLE
cells on a 2-core AMD EPYC, docs/leaderboard.md). On the committed cell's CPU the cells must agree
bit for bit (the CPU model is what a log records: another PyTorch or BLAS on the same CPU model reads
as not reproduced, which it is, bit for bit)."""
TOLERANCES = {"nll": 0.05, "policy_score_last3": 5.0}
"""Metrics off the [0, 1] scale: NLL (unbounded; 0.5-1.1 in the committed cells, so 0.05) and the
policy score (0-100, where IQL's evaluations swing by 15-20 points: 5, the check's own seed-noise
target). Chosen, not measured across CPUs."""


HASHES = ROOT / "datasets" / "suites" / "sha256.json"


@dataclass(frozen=True)
class Part:
    grid: str
    """A committed grid file, relative to the checkout."""
    log: str
    """Its committed results log."""
    teachers: tuple[str, ...]
    seeds: tuple[int, ...]
    running: bool = False
    """The grid is still running: its log (committed as it grows, maybe not yet) has the baselines
    of the cells finished so far, and a report pairs with those."""


@dataclass(frozen=True)
class Suite:
    name: str
    parts: tuple[Part, ...]
    what: str
    metrics: tuple[str, ...] = METRICS
    """What the report pairs (every installed metric plug-in is added)."""


SUITES = {
    "quick": Suite("quick", (Part("datasets/grids/robustness-walker.toml", "docs/results/robustness-walker/results.jsonl",
                                  ("mistake,eps=0.2", "gap,eps=0.2"), (0, 1, 2)),),
                   "walker, 3 x 64, 100 labels, mistake and gap at 0.2, seeds 0-2"),
    "paper": Suite("paper", (Part("datasets/grids/robustness-256-walker.toml",
                                  "docs/results/robustness-256-walker/results.jsonl",
                                  ("mistake,eps=0.2", "adversarial,eps=0.2"), tuple(range(10))),
                             Part("datasets/grids/robustness-256-door-open.toml",
                                  "docs/results/robustness-256-door-open/results.jsonl",
                                  ("mistake,eps=0.2", "adversarial,eps=0.2"), tuple(range(10)))),
                   "walker and door-open, 3 x 256, mistake and adversarial at 0.2, 10 seeds"),
    "policy": Suite("policy", (Part("datasets/grids/policy-check-walker.toml",
                                    "docs/results/policy-check-walker/results.jsonl", ("mistake,eps=0.2",),
                                    tuple(range(10)), running=True),),
                    "walker, quarter-expert pools of 300 episodes, 3 x 256, 100 mistake labels at 0.2, 10 seeds, "
                    "and the policy IQL trains on the reward (about 20 min a cell)",
                    metrics=(*METRICS, "policy_score_last3")),
}


def _part_name(part: Part) -> str:
    return Path(part.grid).stem


def part_grid(part: Part, learner: str, seeds: int | None, out: Path, teachers: tuple[str, ...] | None = None):
    """The part's committed grid with the learner on the learner axis, its seeds cut to ``seeds`` and
    its corruptions to ``teachers`` (None: the suite's)."""
    from bench.grid import parse_grid

    path = ROOT / part.grid
    if not path.is_file():
        raise PrefDataError(f"reward-bench needs this project's checkout: {part.grid} is not there")
    doc = tomllib.loads(path.read_text())
    committed = doc.get("grid", {})
    missing = [t for t in part.teachers if t not in committed.get("teacher", [])]
    if missing:
        raise PrefDataError(f"suite part {part.grid} has no teacher {', '.join(missing)}")
    chosen = list(part.teachers if teachers is None else teachers)
    unknown = [t for t in chosen if t not in part.teachers]
    if unknown:
        raise PrefDataError(f"--teacher {', '.join(unknown)}: the suite's corruptions are {', '.join(part.teachers)}")
    doc["grid"] = {**committed, "teacher": chosen, "learner": [learner],
                   "seed": list(part.seeds[:seeds] if seeds else part.seeds)}
    name = _part_name(part)
    doc["sweep"] = {**doc.get("sweep", {}), "name": f"reward-bench-{name}"}
    doc["sweep"].pop("cache", None)
    return parse_grid(doc, default_name=name, out=out / name, source=path), doc


WHERE_WRITTEN = ("command", "relabelled_from", "array_sha256")
"""Attributes that record where and how a file was written, not what it holds (and the arrays'
checksums, which the arrays themselves enter)."""


def content_sha256(path: Path) -> str:
    """sha256 of a dataset's contents: every array (name, dtype, shape, bytes) and every attribute but
    ``WHERE_WRITTEN``, in name order. The file's own bytes also carry the folder it was written in."""
    import hashlib

    import h5py

    h = hashlib.sha256()

    def visit(name: str, obj) -> None:
        h.update(name.encode())
        for key in sorted(obj.attrs):
            if key not in WHERE_WRITTEN:
                h.update(f"{key}={obj.attrs[key]!r}".encode())
        if isinstance(obj, h5py.Dataset):
            data = obj[()]
            h.update(f"{data.dtype}{data.shape}".encode())
            h.update(np.ascontiguousarray(data).tobytes() if data.dtype != object else repr(data.tolist()).encode())

    with h5py.File(path, "r") as f:
        visit("/", f)
        f.visititems(visit)
    return h.hexdigest()


def check_datasets(grid, suite: str, part: str) -> dict[str, str]:
    """Build the part's datasets (pool, then relabelling) and check each file against the suite's
    committed sha256 for this machine kind. Returns {file name: "verified" | "no hash recorded ..."}."""
    from bench.data import ensure_dataset
    from prefdata.common.machine import machine_kind

    recorded = json.loads(HASHES.read_text()) if HASHES.is_file() else {}
    kind = machine_kind()
    hashes = recorded.get(suite, {}).get(part, {}).get(kind)
    status = {}
    specs = {c.dataset.key: c.dataset for c in grid.cells}
    for spec in specs.values():
        path = ensure_dataset(grid.cache, spec)
        name = f"{spec.name}-{spec.teacher}-seed{spec.seed}"
        got = content_sha256(path)
        if hashes is None:
            status[name] = f"not verified: no hash recorded for {kind}"
        elif name not in hashes:
            status[name] = "not verified: no hash recorded for this file"
        elif hashes[name] != got:
            raise PrefDataError(f"{path}: the suite's dataset {name} has sha256 {got[:16]}..., the committed one "
                                f"{hashes[name][:16]}... on {kind}: this checkout generates other data than the "
                                "baselines were trained on; nothing was trained")
        else:
            status[name] = "verified"
    return status


def record_hashes(suite: str, parts: list[tuple[str, Any]]) -> None:
    """Write this machine kind's dataset hashes of a suite into datasets/suites/sha256.json."""
    from bench.data import ensure_dataset
    from prefdata.common.machine import machine_kind

    recorded = json.loads(HASHES.read_text()) if HASHES.is_file() else {}
    kind = machine_kind()
    for part, grid in parts:
        entry = recorded.setdefault(suite, {}).setdefault(part, {}).setdefault(kind, {})
        for spec in {c.dataset.key: c.dataset for c in grid.cells}.values():
            entry[f"{spec.name}-{spec.teacher}-seed{spec.seed}"] = content_sha256(ensure_dataset(grid.cache, spec))
    HASHES.parent.mkdir(parents=True, exist_ok=True)
    from prefdata.common.atomic import replace_text

    replace_text(HASHES, json.dumps(recorded, indent=1, sort_keys=True) + "\n", "hash table")


def _pairs(records: list[dict], committed: list[dict], learner: str, metrics: tuple[str, ...]) -> list[dict]:
    """Per task, teacher, baseline and metric: the paired differences learner - baseline by seed."""
    from eval.registry import lower_is_better
    from eval.stats import holm, paired_stats, stream

    mine = {(r["axes"]["dataset"], r["axes"]["teacher"], r["axes"]["seed"]): r["metrics"] for r in records}
    base: dict[tuple, dict] = {}
    for r in committed:
        a = r["axes"]
        base.setdefault((a["dataset"], a["teacher"], a.get("learner")), {})[a["seed"]] = r["metrics"]
    rows = []
    for (task, teacher, other), by_seed in sorted(base.items(), key=lambda kv: tuple(map(str, kv[0]))):
        if other == learner:
            continue
        seeds = sorted(s for (t, te, s) in mine if t == task and te == teacher and s in by_seed)
        for metric in metrics:
            d = np.array([mine[(task, teacher, s)].get(metric, math.nan) - by_seed[s].get(metric, math.nan)
                          for s in seeds], float)
            d = d[np.isfinite(d)]
            if not len(d):
                continue
            mean, lo, hi, p = paired_stats(d, stream("reward-bench", task, teacher, other, metric))
            rows.append({"task": task, "teacher": teacher, "baseline": other, "metric": metric, "n": len(d),
                         "mean": mean, "low": lo, "high": hi, "p": p,
                         "better": (mean < 0) if lower_is_better(metric) else (mean > 0)})
    for row, adjusted in zip(rows, holm([r["p"] for r in rows])):
        row["p_holm"] = adjusted
    return rows


def _difference(a: float, b: float) -> float:
    """|a - b|, with two NaNs equal and one NaN a mismatch."""
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    return abs(a - b)


def _reproduction(records: list[dict], committed: list[dict], learner: str, metrics: tuple[str, ...],
                  cpu: str) -> dict | None:
    """Where the learner is among the committed ones: how far its cells are from theirs, and the verdict,
    cell by cell: bit for bit on the committed cell's CPU, within ``TOLERANCE`` (``TOLERANCES``) on
    another or an unrecorded one."""
    same = {(r["axes"]["dataset"], r["axes"]["teacher"], r["axes"]["seed"]): r for r in committed
            if r["axes"].get("learner") == learner}
    cells, largest, bitwise, failed, on_cpu = 0, 0.0, True, [], []
    for r in records:
        k = (r["axes"]["dataset"], r["axes"]["teacher"], r["axes"]["seed"])
        if k not in same:
            continue
        cells += 1
        here = same[k].get("cpu") == cpu
        on_cpu.append(here)
        for m in metrics:
            if m not in r["metrics"] or m not in same[k]["metrics"]:
                continue
            d = _difference(float(r["metrics"][m]), float(same[k]["metrics"][m]))
            largest, bitwise = max(largest, d), bitwise and d == 0
            if d > (0.0 if here else TOLERANCES.get(m, TOLERANCE)):
                failed.append(f"{k[0]}/{k[1]}/seed {k[2]} {m}")
    if not cells:
        return None
    if failed:
        verdict = f"NOT reproduced: {len(failed)} metric(s) off ({', '.join(failed[:3])}{', ...' if len(failed) > 3 else ''})"
    elif all(on_cpu):
        verdict = "reproduced bit for bit"
    else:
        verdict = (f"reproduced within the tolerance {TOLERANCE:g} ({', '.join(f'{k} {v:g}' for k, v in TOLERANCES.items())}"
                   f") on {sum(not x for x in on_cpu)} cell(s) of another or an unrecorded CPU"
                   + (", bit for bit on the rest" if any(on_cpu) else ""))
    cpus = sorted({str(r.get("cpu", "unrecorded")) for r in same.values()})
    return {"cells": cells, "max_abs_difference": largest, "bitwise": bitwise, "committed_cpu": cpus,
            "same_cpu": all(on_cpu), "tolerance": TOLERANCE, "tolerances": TOLERANCES, "verdict": verdict}


def report_markdown(report: dict) -> str:
    lines = [f"# reward-bench {report['suite']}: {report['learner']}", "",
             f"{report['what']}. Ran on {report['cpu']} in {report['wall_s']:.0f} s ({report['cells']} cells); "
             f"the command: `{report['command']}`.", "",
             "Datasets: " + "; ".join(f"{k} {v}" for k, v in report["datasets"].items()) + ".", ""]
    if report["reproduction"]:
        r = report["reproduction"]
        lines += [f"Reproduction of the committed {report['learner']} cells: {r['verdict']}. {r['cells']} cells, "
                  f"largest difference {r['max_abs_difference']:.3g} ({'bit for bit' if r['bitwise'] else 'not bit for bit'}); "
                  f"the committed cells' CPU: {', '.join(r['committed_cpu'])}, this run's: {report['cpu']}.", ""]
    lines += [f"Paired by task, corruption and seed: {report['learner']} minus each committed learner, 95% bootstrap "
              "interval over seeds, Wilcoxon p, Holm across the table. \"better\": the sign says so, not the test.", "",
              "| task | corruption | baseline | metric | seeds | difference [95% CI] | p | p (Holm) | better |",
              "|---|---|---|---|---:|---:|---:|---:|---|"]
    for r in report["comparisons"]:
        lines.append(f"| {r['task']} | {r['teacher']} | {r['baseline']} | {r['metric']} | {r['n']} | {r['mean']:+.3f} "
                     f"[{r['low']:+.3f}, {r['high']:+.3f}] | {r['p']:.3g} | {r['p_holm']:.3g} | "
                     f"{'yes' if r['better'] else 'no'} |")
    return "\n".join(lines) + "\n"


def run_bench(suite_name: str, learner: str, out: Path, seeds: int | None = None, engine: str = "local",
              workers: int | None = None, progress: bool = False, command: str = "",
              teachers: tuple[str, ...] | None = None) -> dict:
    """Run the suite for ``learner`` into ``out`` (resuming), pair it with the committed cells, write
    ``report.md`` and ``report.json``; return the report."""
    from bench.run import run_sweep
    from eval.registry import with_plugins
    from eval.results_log import done_records
    from prefdata.common.machine import cpu_name

    if suite_name not in SUITES:
        raise PrefDataError(f"unknown suite {suite_name!r}; suites: {', '.join(SUITES)}")
    suite = SUITES[suite_name]
    start = time.perf_counter()
    grids = [(part, *part_grid(part, learner, seeds, out, teachers)) for part in suite.parts]  # all checked first
    datasets: dict[str, str] = {}
    for part, grid, _ in grids:
        datasets.update(check_datasets(grid, suite_name, _part_name(part)))
    records, committed = [], []
    for part, grid, _doc in grids:
        done = run_sweep(grid, engine=engine, workers=workers, progress=progress)
        records += [r for r in done.values() if r["status"] == "done"]
        log = ROOT / part.log  # a grid still running may not have committed its log yet
        committed += [r for _, r in (done_records([log], None) if log.is_file() else [])
                      if r["axes"].get("teacher") in grid.axes["teacher"] and r["axes"].get("seed") in grid.axes["seed"]]
    metrics = with_plugins(suite.metrics)
    report = {"suite": suite_name, "what": suite.what, "learner": learner, "cpu": cpu_name(), "command": command,
              "cells": len(records), "wall_s": time.perf_counter() - start, "datasets": datasets,
              "reproduction": _reproduction(records, committed, learner, metrics, cpu_name()),
              "comparisons": _pairs(records, committed, learner, metrics)}
    from prefdata.common.atomic import replace_text

    replace_text(out / "report.json", json.dumps(report, indent=1, allow_nan=True) + "\n", "report")
    replace_text(out / "report.md", report_markdown(report), "report")
    return report


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.suite record-hashes SUITE [--seeds N]``: generate a suite's datasets in a
    temporary folder and record this machine kind's sha256 of each (maintainers, after a change
    that is meant to change the data)."""
    import argparse
    import tempfile

    p = argparse.ArgumentParser(prog="python -m bench.suite")
    p.add_argument("what", choices=("record-hashes",))
    p.add_argument("suite", choices=list(SUITES))
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--reuse", default=None, metavar="DIR",
                   help="take the datasets a sweep of each part already generated, in DIR/PART/datasets "
                        "(e.g. runs/sweeps), instead of generating them in a temporary folder")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.reuse) if args.reuse else Path(tmp)
        grids = [(_part_name(part), part_grid(part, "pebble", args.seeds, base)[0]) for part in SUITES[args.suite].parts]
        record_hashes(args.suite, grids)
    print(f"recorded in {HASHES}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
