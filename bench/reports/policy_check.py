"""The policy check's report: its resolution per task, the learners' policy scores, and which offline
metric predicts the policy, as ``datasets/grids/policy-check-notes.md`` registered it (its list and
test before the grid ran; each later addition dated there against the grid's progress).

    python -m bench.reports.policy_check LOG [LOG ...] [--rescore FILE] [--out FILE] [--resamples N]

``LOG``: results logs of policy grids (``datasets/grids/policy-check-*.toml``; several are read
together, a cell taken from the first log that has it). A first line says how many of each task's
cells have finished (a grid's log lists its pending cells too), so that the report of a grid still
running says so. Per task (a grid dataset):

1. **Resolution**: the task's policy learner (IQL, or %BC where a grid's [policy] table sets
   ``keep_top`` and temperature 0; named in the tables) on the true reward and on a zero reward,
   each seed on its own data: their
   means and seed-to-seed standard deviations, true minus zero paired by seed with its 95% bootstrap
   interval over seeds, and the two targets (a gap of at least 40 points, a true-reward standard
   deviation of at most 5).
   With ``--rescore FILE`` (``bench.reports.policy_rescore --out``: the cells' final policies scored
   again on more episodes after the run, matched to their cells by folder key), the same table on that
   score, labelled as rescored.
2. **Learners**: every learner's policy score (``policy_score_last3``: the mean of the policy's last three
   evaluations) with its interval over seeds, and its paired difference from PEBBLE by seed (bootstrap
   interval, Wilcoxon p). Holm runs over the registered family (``VERSUS``: mcp, coteach and rime on
   every task, a comparison not yet possible or of all-zero differences counting with p = 1);
   ``oracle`` and ``oracle-1000`` are shown against PEBBLE the same way, outside the family.
3. **Which offline metric predicts the policy**: for each metric of ``METRICS`` the Spearman rank
   correlation between the metric (negated where lower is better, so that a positive correlation
   always means "better by the metric, better policy") and the policy score across the task's cells
   whose reward is learned; its 95% interval from resampling seeds (a seed's cells together, since
   they share a dataset), its two-sided permutation p (the scores permuted across cells, as
   registered: cells of one seed share a dataset, so this p is somewhat optimistic beside the seed
   bootstrap), Holm's correction over the registered family of ``FAMILY`` tests. Beside it, not corrected with it: the within-seed reading
   (the correlation across one seed's learners, averaged over seeds, with a bootstrap interval over
   seeds). Wording: "predicts the policy" where Holm rejects at 0.05 ("(inversely)" with a negative
   rho), "no association shown" where it does not, "not computable on this task" for a metric no
   learned-reward cell of the task has (EPIC on the simulators); nothing is called equivalent (no
   equivalence test was registered). A bootstrap resample with no defined rho (every drawn cell tied
   on the metric or the score) is left out of the interval, and the report counts any it left out.
4. **Cost**: each learner's wall time per cell from the records (``wall_s``: the attempt that
   finished the cell, with whatever ran beside it and any pause; a cell resumed after a stop counts only that
   attempt, and the first cell of a seed includes building the seed's dataset), its median, range
   and total, and the CPUs the records name.

Everything random is drawn from ``eval.stats.stream`` keyed by what it computes: the same logs give
the same bytes.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

SCORE = "policy_score_last3"
MANY = "policy_score_final_many"
"""The final policy on the [policy] table's final_episodes episodes: a second resolution reading
where a grid records it (registered in datasets/grids/policy-check-notes.md), not the verdict."""
METRICS = ("spearman_episode", "spearman_step", "spearman_q4", "accuracy_oracle", "ece", "nll", "epic",
           "accuracy_labels")
"""The offline metrics registered in datasets/grids/policy-check-notes.md, in its order."""
REFERENCES = ("true", "zero")
"""Cells that train no reward: the resolution's lines, not among the metric test's cells."""
RESCORED = "policy_score_rescored"
"""A cell's final policy scored again after the run (``--rescore``): walker's registered 100-episode reading."""
GAP, SPREAD, ALPHA = 40.0, 5.0, 0.05
VERSUS = ("mcp", "coteach", "rime")
"""The learners tested against PEBBLE, on every task: Holm's family of the learner comparisons
(registered in datasets/grids/policy-check-notes.md, point 3). Other learned rewards (oracle,
oracle-1000) are compared the same way as references outside it."""
VERSUS_TASKS = 2
"""Tasks the learner family was registered on (walker and cheetah): the family is at least
``len(VERSUS) * VERSUS_TASKS`` tests, a comparison not yet possible counting with p = 1."""
FAMILY = 16
"""Holm's family as registered: eight metrics on two tasks. A test the logs cannot run yet (a task
not started, a metric missing) counts with p = 1, so an adjusted p never shrinks as tests are added."""


def policy_learner(policy: dict) -> str:
    """What trained a cell's policy, from its [policy] settings: IQL, or behaviour cloning (temperature
    0), on the whole pool or its top episodes (``keep_top``: %BC)."""
    top = float(policy.get("keep_top", 1.0))
    if float(policy.get("temperature", 3.0)) == 0:
        return f"{top:.0%} BC" if top < 1 else "behaviour cloning"
    return f"IQL on the top {top:.0%} of episodes" if top < 1 else "IQL"


def read_cells(paths: Sequence[Path], learners: dict[str, str] | None = None,
               keys: dict[str, tuple[str, str, int]] | None = None,
               records: dict[tuple[str, str, int], dict] | None = None) -> dict[str, dict[tuple[str, int], dict]]:
    """{task: {(learner, seed): metrics}} over the logs' finished cells; ``learners``, if given, gets
    each task's policy learner (``policy_learner``), ``keys`` each cell's folder key (the first 12
    hex digits of its key) -> (task, learner, seed), ``records`` each cell's whole record."""
    from eval.results_log import done_records
    from prefdata.common.errors import PrefDataError

    out: dict[str, dict[tuple[str, int], dict]] = {}
    teachers: dict[str, set] = {}
    policies: dict[str, set] = {}
    for _, r in done_records(list(paths), None):
        a = r["axes"]
        score = r.get("metrics", {}).get(SCORE)
        if "learner" not in a or not isinstance(score, (int, float)) or not math.isfinite(score):
            continue
        teachers.setdefault(str(a["dataset"]), set()).add(a.get("teacher"))
        policies.setdefault(str(a["dataset"]), set()).add(policy_learner(r.get("config", {}).get("policy", {})))
        cell = (str(a["learner"]), int(a["seed"]))
        if cell not in out.setdefault(str(a["dataset"]), {}):
            out[str(a["dataset"])][cell] = dict(r["metrics"])
            if keys is not None and r.get("key"):
                keys[str(r["key"])[:12]] = (str(a["dataset"]), *cell)
            if records is not None:
                records[(str(a["dataset"]), cell[0], cell[1])] = r
    mixed = sorted(t for t, s in teachers.items() if len(s) > 1)
    if mixed:
        raise PrefDataError(f"the logs hold cells of several teachers on {mixed[0]}: give one policy grid's log a task")
    mixed = sorted(t for t, s in policies.items() if len(s) > 1)
    if mixed:
        raise PrefDataError(f"the logs hold cells of several policy learners on {mixed[0]} "
                            f"({', '.join(sorted(policies[mixed[0]]))}): give one policy grid's log a task")
    if learners is not None:
        learners.update({t: next(iter(s)) for t, s in policies.items()})
    return out


def _ranks(x: np.ndarray) -> np.ndarray:
    """Average ranks along the last axis (ties share their mean rank), as scipy's rankdata."""
    from scipy.stats import rankdata

    return rankdata(x, axis=-1)


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho of two samples (NaN where either is constant or shorter than 3)."""
    if len(x) < 3:
        return math.nan
    rx, ry = _ranks(x), _ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt(float((rx * rx).sum() * (ry * ry).sum()))
    return float((rx * ry).sum() / den) if den > 0 else math.nan


def resolution(cells: dict[tuple[str, int], dict], rng: np.random.Generator, key: str = SCORE) -> dict:
    """The reference lines on score ``key`` (cells without it left out)."""
    from eval.stats import bootstrap_ci

    true = {s: m[key] for (lr, s), m in cells.items() if lr == "true" and _finite(m.get(key))}
    zero = {s: m[key] for (lr, s), m in cells.items() if lr == "zero" and _finite(m.get(key))}
    seeds = sorted(set(true) & set(zero))
    t, z = np.array(list(true.values()), float), np.array(list(zero.values()), float)
    gap = np.array([true[s] - zero[s] for s in seeds], float)
    lo, hi = bootstrap_ci(gap, rng) if len(gap) > 1 else (math.nan, math.nan)
    t_sd = float(t.std(ddof=1)) if len(t) > 1 else math.nan
    return {"true_seeds": len(t), "true_mean": float(t.mean()) if len(t) else math.nan, "true_sd": t_sd,
            "zero_seeds": len(z), "zero_mean": float(z.mean()) if len(z) else math.nan,
            "zero_sd": float(z.std(ddof=1)) if len(z) > 1 else math.nan, "paired_seeds": len(seeds),
            "gap": float(gap.mean()) if len(gap) else math.nan, "gap_low": lo, "gap_high": hi,
            "gap_met": bool(len(gap) and gap.mean() >= GAP), "spread_met": bool(math.isfinite(t_sd) and t_sd <= SPREAD)}


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def learner_rows(task: str, cells: dict[tuple[str, int], dict]) -> list[dict]:
    """Each learner's score and its paired difference from PEBBLE; Holm is ``analyse``'s, over every task."""
    from eval.stats import bootstrap_ci, paired_stats, stream

    by: dict[str, dict[int, float]] = {}
    for (lr, s), m in cells.items():
        by.setdefault(lr, {})[s] = float(m[SCORE])
    rows = []
    for lr in sorted(by, key=lambda n: (n not in REFERENCES, n)):
        x = np.array([v for _, v in sorted(by[lr].items())], float)
        lo, hi = bootstrap_ci(x, stream("policy-check", task, lr)) if len(x) > 1 else (math.nan, math.nan)
        row: dict[str, Any] = {"learner": lr, "seeds": len(x), "mean": float(x.mean()), "low": lo, "high": hi}
        base = by.get("pebble", {})
        if lr != "pebble" and lr not in REFERENCES and base:
            seeds = sorted(set(by[lr]) & set(base))
            d = np.array([by[lr][s] - base[s] for s in seeds], float)
            mean, dlo, dhi, p = paired_stats(d, stream("policy-check", task, lr, "pebble"))
            row.update(vs_pebble=mean, vs_low=dlo, vs_high=dhi, p=p, paired=len(d), family=lr in VERSUS)
        rows.append(row)
    return rows


def versus_verdict(row: dict) -> str:
    if not row.get("family"):
        return "reference, outside the family"
    q = row.get("p_holm", math.nan)
    if _finite(q) and q < ALPHA:
        return "better than PEBBLE" if row["vs_pebble"] > 0 else "worse than PEBBLE"
    return "no difference shown"


def metric_test(task: str, cells: dict[tuple[str, int], dict], metric: str, resamples: int) -> dict:
    """The registered test of one metric on one task (the module docstring, item 3)."""
    from eval.registry import lower_is_better
    from eval.stats import stream

    sign = -1.0 if lower_is_better(metric) else 1.0
    learned = [k for k in cells if k[0] not in REFERENCES]
    keys = sorted(k for k in learned if _finite(cells[k].get(metric)))
    x = np.array([sign * cells[k][metric] for k in keys], float)
    y = np.array([cells[k][SCORE] for k in keys], float)
    seeds = np.array([k[1] for k in keys])
    rho = spearman(x, y)
    out = {"task": task, "metric": metric, "cells": len(keys), "seeds": len(set(seeds.tolist())), "rho": rho,
           "low": math.nan, "high": math.nan, "p": math.nan, "within": math.nan, "within_low": math.nan,
           "within_high": math.nan, "computable": bool(keys) or not learned}
    if not math.isfinite(rho):
        return out
    rng = stream("policy-check", task, metric, "bootstrap")
    unique = np.unique(seeds)
    members = {s: np.flatnonzero(seeds == s) for s in unique}
    boot = []
    for _ in range(resamples):
        idx = np.concatenate([members[s] for s in rng.choice(unique, len(unique))])
        boot.append(spearman(x[idx], y[idx]))
    b = np.array(boot, float)
    b = b[np.isfinite(b)]
    out["dropped"] = resamples - len(b)
    if len(b):
        out["low"], out["high"] = (float(v) for v in np.percentile(b, [2.5, 97.5]))
    perm = stream("policy-check", task, metric, "permutation")
    hits = sum(abs(spearman(x, perm.permutation(y))) >= abs(rho) - 1e-12 for _ in range(resamples))
    out["p"] = (1 + hits) / (1 + resamples)
    within = np.array([spearman(x[i], y[i]) for i in members.values()], float)
    within = within[np.isfinite(within)]
    if len(within):
        out["within"] = float(within.mean())
        if len(within) > 1:
            w_rng = stream("policy-check", task, metric, "within")
            means = [within[w_rng.integers(0, len(within), len(within))].mean() for _ in range(resamples)]
            out["within_low"], out["within_high"] = (float(v) for v in np.percentile(means, [2.5, 97.5]))
    return out


def read_rescores(paths: Sequence[Path], keys: dict[str, tuple[str, str, int]]) -> tuple[dict, int]:
    """{(task, learner, seed): score} from ``policy_rescore --out`` files, each row matched to its cell
    by the 12-hex key that ends its cell folder's name; and the episodes they were scored on. A row of
    no cell in the logs, a cell rescored twice or files of different episode counts are refused."""
    import json

    from bench.reports.policy_rescore import row_key
    from prefdata.common.errors import PrefDataError

    scores: dict[tuple[str, str, int], float] = {}
    episodes: set[int] = set()
    for path in paths:
        try:
            rows = json.loads(Path(path).read_text())["rows"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise PrefDataError(f"{path} is not a policy_rescore file ({type(e).__name__}: {e})") from None
        for row in rows:
            key = row_key(row)
            cell = keys.get(key) if key is not None else None
            if cell is None:
                raise PrefDataError(f"{path}: {row.get('run')} is no cell the report reads from the logs given "
                                    "(a finished cell of theirs, the first log's where two hold it)")
            if cell in scores:
                raise PrefDataError(f"{path}: the cell {row.get('run')} is rescored twice")
            try:
                scores[cell] = float(row["score"])
                episodes.add(int(row["episodes"]))
            except (KeyError, TypeError, ValueError) as e:
                raise PrefDataError(f"{path}: the row of {row.get('run')} has no usable score and episodes "
                                    f"({type(e).__name__}: {e})") from None
    if len(episodes) > 1:
        raise PrefDataError(f"the rescore files score on different numbers of episodes ({sorted(episodes)})")
    return scores, episodes.pop() if episodes else 0


def completeness(paths: Sequence[Path]) -> dict[str, dict[str, int]]:
    """{task: {"done": n, "failed": n, "cells": n}}: how many of each task's cells in the logs have
    finished (a grid's log lists every cell of the grid, pending ones included), so that a report of a
    grid still running says so. A cell (its axes) in several logs counts once, done where any log has it done."""
    from eval.results_log import load_results

    status: dict[tuple[str, str], str] = {}
    for path in paths:
        for r in load_results(path):
            axes = r.get("axes") or {}
            if "dataset" not in axes:
                continue
            cell = (str(axes["dataset"]), json.dumps(axes, sort_keys=True, default=str))  # a cell is its axes
            now, before = str(r.get("status")), status.get(cell)
            status[cell] = "done" if "done" in (now, before) else "failed" if "failed" in (now, before) else now
    out: dict[str, dict[str, int]] = {}
    for (task, _), state in status.items():
        row = out.setdefault(task, {"done": 0, "failed": 0, "cells": 0})
        row["cells"] += 1
        row["done"] += state == "done"
        row["failed"] += state == "failed"
    return out


def costs(paths: Sequence[Path]) -> dict[str, dict]:
    """{task: {"learners": {learner: {"cells", "median_s", "min_s", "max_s", "total_s"}}, "total_s", "cpus",
    "untimed"}} from the finished cells' ``wall_s``, over the cells ``read_cells`` reads; a cell
    without a wall time is counted in ``untimed``. Tasks in the order the logs first name them."""
    records: dict[tuple[str, str, int], dict] = {}
    read_cells(paths, records=records)
    return _costs(records)


def _costs(records: dict[tuple[str, str, int], dict]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    walls: dict[str, dict[str, list[float]]] = {}
    for (task, learner, _), r in records.items():
        row = out.setdefault(task, {"cpus": set(), "untimed": 0})
        if r.get("cpu"):
            row["cpus"].add(str(r["cpu"]))
        wall = r.get("wall_s")
        if isinstance(wall, (int, float)) and math.isfinite(wall):
            walls.setdefault(task, {}).setdefault(learner, []).append(float(wall))
        else:
            row["untimed"] += 1
    for task, row in out.items():
        learners = {learner: {"cells": len(w), "median_s": float(np.median(w)), "min_s": min(w), "max_s": max(w),
                              "total_s": float(sum(w))} for learner, w in walls.get(task, {}).items()}
        row.update(learners=learners, total_s=float(sum(r["total_s"] for r in learners.values())),
                   cpus=sorted(row["cpus"]))
    return out


def analyse(paths: Sequence[Path], resamples: int = 10_000, rescores: Sequence[Path] = ()) -> dict:
    from eval.stats import holm, stream

    policy: dict[str, str] = {}
    keys: dict[str, tuple[str, str, int]] = {}
    records: dict[tuple[str, str, int], dict] = {}
    tasks = read_cells(paths, policy, keys, records)
    rescored, episodes = read_rescores(rescores, keys) if rescores else ({}, 0)
    for (task, learner, seed), v in rescored.items():
        tasks[task][(learner, seed)][RESCORED] = v
    report: dict = {"tasks": {}, "metrics": [], "rescored_episodes": episodes, "completeness": completeness(paths),
                    "costs": _costs(records)}
    for task, cells in tasks.items():
        report["tasks"][task] = {"policy": policy[task],
                                 "resolution": resolution(cells, stream("policy-check", task, "resolution")),
                                 "learners": learner_rows(task, cells)}
        if any(MANY in m for m in cells.values()):  # registered beside the verdict (policy-check-notes.md)
            report["tasks"][task]["resolution_many"] = resolution(cells, stream("policy-check", task, "resolution", MANY),
                                                                  MANY)
        if any(RESCORED in m for m in cells.values()):
            report["tasks"][task]["resolution_rescored"] = resolution(
                cells, stream("policy-check", task, "resolution", RESCORED), RESCORED)
        report["metrics"] += [metric_test(task, cells, m, resamples) for m in METRICS]
    # the learners against PEBBLE: Holm over the registered family, across the tasks
    versus = [r for t in report["tasks"].values() for r in t["learners"] if r.get("family")]
    padded = [r["p"] if _finite(r["p"]) else 1.0 for r in versus]
    padded += [1.0] * max(0, len(VERSUS) * VERSUS_TASKS - len(padded))
    report["versus_family"] = len(padded)
    for r, adj in zip(versus, holm(padded)):
        r["p_holm"] = adj
    for t in report["tasks"].values():
        for r in t["learners"]:
            if "vs_pebble" in r:
                r["verdict"] = versus_verdict(r)
    pvalues = [r["p"] for r in report["metrics"]]
    family = [p if math.isfinite(p) else 1.0 for p in pvalues] + [1.0] * max(0, FAMILY - len(pvalues))
    report["family"] = max(FAMILY, len(pvalues))
    for row, adj in zip(report["metrics"], holm(family)):
        row["p_holm"] = adj if math.isfinite(row["p"]) else math.nan
        q = row["p_holm"]
        row["verdict"] = (("predicts the policy (inversely)" if row["rho"] < 0 else "predicts the policy")
                          if math.isfinite(q) and q < ALPHA else
                          "no association shown" if math.isfinite(q) else
                          "not computable on this task" if not row["computable"] else "too few cells")
    return report


def _f(v: float, fmt: str = ".1f") -> str:
    return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "-"


def _resolution_row(task: str, r: dict, policy: str) -> str:
    return (f"| {task} | {policy} | {r['true_seeds']}, {_f(r['true_mean'])} ({_f(r['true_sd'])}) | {r['zero_seeds']}, "
            f"{_f(r['zero_mean'])} ({_f(r['zero_sd'])}) | {_f(r['gap'])} [{_f(r['gap_low'])}, "
            f"{_f(r['gap_high'])}], {r['paired_seeds']} | {'yes' if r['gap_met'] else 'no'} | "
            f"{'yes' if r['spread_met'] else 'no'} |")


def markdown(report: dict, sources: Sequence[str]) -> str:
    lines = ["# The policy check", "",
             "Written by `python -m bench.reports.policy_check " + " ".join(sources) + "`; the analysis is the one "
             "registered in `datasets/grids/policy-check-notes.md` (its metric list and test before the grid ran; each "
             "later addition dated there against the grid's progress). Score: the policy's normalised "
             "score averaged over its last three evaluations (0 random, 100 the zoo's best); the policy learner "
             "of each task is named beside it.", ""]
    done = report.get("completeness", {})
    if done:
        running = any(c["done"] + c["failed"] < c["cells"] for c in done.values())
        lines += ["Cells finished: " + "; ".join(
                      f"{task} {c['done']} of {c['cells']}" + (f" ({c['failed']} failed)" if c["failed"] else "")
                      for task, c in done.items())
                  + (". A grid still running: every figure below is over its finished cells, and a verdict may "
                     "change as the others finish." if running else "."),
                  ""]
    lines += ["## Resolution", "",
             "| task | policy learner | true: seeds, mean (sd) | zero: seeds, mean (sd) | true - zero [95% CI], "
             "paired seeds | gap >= 40 | true sd <= 5 |", "|---|---|---:|---:|---:|---|---|"]
    for task, t in report["tasks"].items():
        lines.append(_resolution_row(task, t["resolution"], t["policy"]))
    many = {task: t["resolution_many"] for task, t in report["tasks"].items() if "resolution_many" in t}
    if many:
        lines += ["", "The same on the final policy's score over the [policy] table's final_episodes episodes "
                  f"(`{MANY}`), registered beside the verdict, not in its place:", "",
                  "| task | policy learner | true: seeds, mean (sd) | zero: seeds, mean (sd) | true - zero [95% CI], "
                  "paired seeds | gap >= 40 | true sd <= 5 |", "|---|---|---:|---:|---:|---|---|"]
        for task, r in many.items():
            lines.append(_resolution_row(task, r, report["tasks"][task]["policy"]))
    rescored = {task: t["resolution_rescored"] for task, t in report["tasks"].items() if "resolution_rescored" in t}
    if rescored:
        lines += ["", f"The same on the cells' final policies rescored after the run on {report['rescored_episodes']} "
                  "episodes (`bench.reports.policy_rescore`, `--rescore`), registered beside the verdict, not in its place:",
                  "", "| task | policy learner | true: seeds, mean (sd) | zero: seeds, mean (sd) | true - zero [95% CI], "
                  "paired seeds | gap >= 40 | true sd <= 5 |", "|---|---|---:|---:|---:|---|---|"]
        for task, r in rescored.items():
            lines.append(_resolution_row(task, r, report["tasks"][task]["policy"]))
    for task, t in report["tasks"].items():
        lines += ["", f"## Learners on {task} ({t['policy']})", "",
                  "| learner | seeds | score [95% CI] | minus PEBBLE, paired [95% CI] | p | p (Holm) | verdict |",
                  "|---|---:|---:|---:|---:|---:|---|"]
        for r in t["learners"]:
            paired = (f"{_f(r['vs_pebble'], '+.1f')} [{_f(r['vs_low'], '+.1f')}, {_f(r['vs_high'], '+.1f')}] "
                      f"({r['paired']} seeds) | {_f(r['p'], '.3g')} | {_f(r.get('p_holm', math.nan), '.3g')} | "
                      f"{r['verdict']}") if "vs_pebble" in r else "- | - | - | -"
            lines.append(f"| {r['learner']} | {r['seeds']} | {_f(r['mean'])} [{_f(r['low'])}, {_f(r['high'])}] | "
                         f"{paired} |")
        lines += ["", f"Holm over the registered family of {report['versus_family']} comparisons ({', '.join(VERSUS)} "
                  "against PEBBLE on every task; one not yet possible counts with p = 1); oracle and oracle-1000 are "
                  "references outside it."]
    lines += ["", "## Which offline metric predicts the policy", "",
              "Spearman's rho between the metric (lower-is-better metrics negated) and the policy score across a "
              "task's learned-reward cells; the interval resamples seeds with their cells; p is a permutation "
              f"test; Holm over the registered family of {report['family']} tests (a test not yet possible counts "
              "with p = 1). The within-seed reading is not corrected with it.", "",
              "| task | metric | cells (seeds) | rho [95% CI] | p | p (Holm) | verdict | within-seed rho [95% CI] |",
              "|---|---|---:|---:|---:|---:|---|---:|"]
    for r in report["metrics"]:
        lines.append(f"| {r['task']} | {r['metric']} | {r['cells']} ({r['seeds']}) | {_f(r['rho'], '.2f')} "
                     f"[{_f(r['low'], '.2f')}, {_f(r['high'], '.2f')}] | {_f(r['p'], '.3g')} | "
                     f"{_f(r['p_holm'], '.3g')} | {r['verdict']} | {_f(r['within'], '.2f')} "
                     f"[{_f(r['within_low'], '.2f')}, {_f(r['within_high'], '.2f')}] |")
    lines += ["", "`accuracy_labels` is accuracy against the cell's own teacher: on the oracle and oracle-1000 cells that "
              "teacher is the oracle, so there it is close to `accuracy_oracle` (datasets/grids/policy-check-notes.md, "
              "point 2)."]
    dropped = [f"{r['task']} {r['metric']} ({r['dropped']})" for r in report["metrics"] if r.get("dropped")]
    if dropped:
        lines += ["", "Bootstrap resamples with no defined rho (every drawn cell tied), left out of the interval: "
                  + ", ".join(dropped) + "."]
    lines += _cost_lines(report.get("costs", {}))
    return "\n".join(lines) + "\n"


def _cost_lines(costs: dict[str, dict]) -> list[str]:
    if not costs:
        return []
    lines = ["", "## Cost", "",
             "Wall time of each finished cell as its record gives it (`wall_s`): the attempt that finished the "
             "cell, with whatever else ran on the machine and any pause of the grid in it (the committed grids ran "
             "two workers on a 2-core machine, paused while a test suite ran); a cell resumed after a stop counts "
             "only that last attempt, and the first cell of a seed also built the seed's dataset. Minutes.", "",
             "| task | learner | cells | median | range | total |", "|---|---|---:|---:|---:|---:|"]
    for task, c in costs.items():
        for learner, r in c["learners"].items():
            lines.append(f"| {task} | {learner} | {r['cells']} | {r['median_s'] / 60:.1f} | "
                         f"{r['min_s'] / 60:.1f}-{r['max_s'] / 60:.1f} | {r['total_s'] / 60:.0f} |")
    for task, c in costs.items():
        untimed = c["untimed"]
        lines += ["", f"{task}: {c['total_s'] / 3600:.1f} worker-hours of cells in all (the cells' wall times summed), on "
                  + (", ".join(c["cpus"]) if c["cpus"] else "a CPU the records do not name")
                  + (f"; {untimed} {'cell has' if untimed == 1 else 'cells have'} no wall time, left out"
                     if untimed else "") + "."]
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.reports.policy_check", description=__doc__.splitlines()[0])
    p.add_argument("logs", nargs="+", help="results logs of policy grids")
    p.add_argument("--rescore", action="append", default=[], metavar="FILE",
                   help="a policy_rescore --out file: a resolution table on the rescored final policies; repeatable")
    p.add_argument("--out", default=None, help="write the markdown here (default: print it)")
    p.add_argument("--resamples", type=int, default=10_000, help="bootstrap resamples and permutations (10 000)")
    args = p.parse_args(argv)
    from prefdata.common.errors import PrefDataError

    missing = [x for x in [*args.logs, *args.rescore] if not Path(x).is_file()]
    if missing:
        raise PrefDataError(f"no such file: {missing[0]}")
    sources = [*args.logs, *(x for f in args.rescore for x in ("--rescore", f))]
    text = markdown(analyse([Path(x) for x in args.logs], args.resamples, [Path(x) for x in args.rescore]), sources)
    if args.out is None:
        print(text, end="")
        return 0
    from prefdata.common.atomic import replace_text

    replace_text(args.out, text, "report")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as e:  # one line, exit 2, for a bad log
        from prefdata.common.errors import PrefDataError

        if not isinstance(e, PrefDataError):
            raise
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
