"""The robustness benchmark's report: sweep results logs in, ``docs/results.md`` and its figures out.

    python -m bench.reports.robustness LOG.jsonl [LOG.jsonl ...] --out docs/results.md \
        --figures docs/figures/robustness [--notes datasets/grids/robustness-notes.md] \
        [--policy POLICY_LOG.jsonl] [--noise NOISE_LOG.jsonl] [--force]

A ``--policy`` log (a grid with a ``[policy]`` table: every cell's reward also trains IQL on the
pool) gets its own section, the same paired statistics on the policy's score beside the reward's
Spearman: its cells are never pooled with the robustness tables' cells, which share their keys.

Statistics (all over paired seeds: the same dataset, split, initial weights and batch order):
- per cell (task x teacher) and learner: the mean of learner minus PEBBLE, its 95% percentile
  bootstrap CI over seeds (10 000 resamples; each comparison its own random stream, seeded by what it
  compares, so a CI stays the same when another log joins the report) and the two-sided Wilcoxon
  signed-rank p; the p-values are also Holm-adjusted over every comparison of a table (stated
  beside it), since a table makes tens of comparisons at once;
- over cells: the IQM of the learner-minus-PEBBLE differences and the probability of improvement
  P(learner > PEBBLE) (``eval.stats``, rliable's definitions), each with a 95% stratified
  bootstrap CI that resamples seeds within each cell (cells that share a seed are not pooled as if
  independent: each cell is its own stratum).
Nothing here knows which learner should win; the notes file holds the reading, written after.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from eval.plots import save_figure
from eval.registry import metric as declared
from eval.results_log import done_records, fmt, machines_text
from eval.stats import bootstrap_ci, holm, iqm_over_tasks, paired_stats, probability_of_improvement, stratified_bootstrap_ci, stream
from prefdata.common.atomic import atomic_path, check_writable
from prefdata.common.cli import example, run_cli
from prefdata.common.errors import PrefDataError
from prefdata.common.readers import Num, Opt

BASELINE = "pebble"
METRICS = ("spearman_episode", "accuracy_oracle", "epic", "ece", "ece_labels", "nll")
"""The metrics with a section of their own (titles and directions from ``eval.registry``)."""
STRATIFIED_RESAMPLES = 2000


def matched_smoothing(beta: float, p_differ: float = 0.5) -> float:
    """The label-smoothing alpha whose targets (1 - alpha, alpha) have the mean entropy of MCP's.

    MCP's loss averages the original pairs (one-hot targets, entropy 0) and the mixed pairs; a mixed
    pair's target is one-hot when both partners carry the same label and (lambda, 1 - lambda) when
    they differ (probability ``p_differ``, 0.5 for balanced labels), lambda ~ Beta(beta, beta). So the
    mean target entropy is 0.5 * p_differ * E[H(lambda)], and alpha solves H(alpha) = that.
    beta 8 gives 0.039, beta 0.5 gives 0.020."""
    from scipy import integrate, optimize

    def h(x: float) -> float:
        return 0.0 if x <= 0 or x >= 1 else -(x * math.log(x) + (1 - x) * math.log(1 - x))

    mean_h = integrate.quad(lambda lam: h(lam) * stats.beta.pdf(lam, beta, beta), 0, 1)[0]
    target = 0.5 * p_differ * mean_h
    return float(optimize.brentq(lambda a: h(a) - target, 1e-12, 0.5))


ROBUSTNESS_RECORD = {"axes": {"teacher": str, "learner": str, "seed": Num(int, 0)},
                     "dataset": {"pool": Opt({"env": Opt(str)}), "name": Opt(str)}}
"""The fields of a finished robustness cell the report reads (beyond the results log's own)."""


def robustness_rows(paths: Sequence[Path]) -> list[dict]:
    """The finished cells of the logs, flattened: env, teacher, learner, seed, metrics, wall_s."""
    out = []
    for path, r in done_records(paths, ROBUSTNESS_RECORD):
        axes, pool = r["axes"], r["dataset"].get("pool") or {}
        train = (r.get("config") or {}).get("train") or {}
        scale = f"{train.get('layers', '?')}x{train.get('hidden', '?')}"
        env = pool.get("env") or r["dataset"].get("name")
        out.append({"grid": path.parent.name, "env": f"{env} {scale}", "scale": scale,
                    "n": pool.get("n"), "teacher": axes["teacher"], "learner": axes["learner"],
                    "seed": int(axes["seed"]), "wall_s": float(r.get("wall_s", math.nan)), "cpu": r.get("cpu"),
                    **r["metrics"]})
    return out


def paired(records: list[dict], metric: str) -> dict[tuple, dict[str, dict[int, float]]]:
    """{(env, n, teacher): {learner: {seed: value}}} for one metric (NaN values dropped)."""
    table: dict[tuple, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for r in records:
        value = r.get(metric)
        if isinstance(value, (int, float)) and math.isfinite(value):
            table[(r["env"], r["n"], r["teacher"])][r["learner"]][r["seed"]] = float(value)
    return table


def difference(by_learner: dict[str, dict[int, float]], learner: str) -> np.ndarray:
    """Learner minus PEBBLE on the seeds both have, in seed order."""
    a, b = by_learner.get(learner, {}), by_learner.get(BASELINE, {})
    seeds = sorted(set(a) & set(b))
    return np.array([a[s] - b[s] for s in seeds])


def p_text(p: float, digits: int = 3) -> str:
    """A p value as the tables print it: 'p 0.031', 'p < 0.001' below what ``digits`` can show."""
    floor = 10.0 ** -digits
    return f"p < {floor:.{digits}f}" if math.isfinite(p) and p < floor else f"p {fmt(p, digits)}"


def paired_text(mean: float, lo: float, hi: float, p: float, adjusted: float, digits: int = 3) -> str:
    """A table entry: mean [CI] (p; Holm-adjusted p), bold when the adjusted p is below 0.05."""
    mark = "**" if math.isfinite(adjusted) and adjusted < 0.05 else ""
    return f"{mark}{fmt(mean, digits)}{mark} [{fmt(lo, digits)}, {fmt(hi, digits)}] ({p_text(p)}; {fmt(adjusted, 2)})"


def _learners(records: list[dict]) -> list[str]:
    seen: list[str] = []
    for r in records:
        if r["learner"] not in seen:
            seen.append(r["learner"])
    return [BASELINE] + [x for x in seen if x != BASELINE] if BASELINE in seen else seen


def metric_section(records: list[dict], metric: str, title: str | None = None, aggregates: bool = True) -> str:
    """One table per network size (each its own Holm family: the sizes answer separate questions, and
    a family that pooled them could not pass a correction with 10 seeds), each followed by the
    aggregates over its corrupted cells unless ``aggregates`` is off."""
    table = paired(records, metric)
    higher = declared(metric).higher_is_better
    better = "higher" if higher else "lower"
    lines = [f"### {title or declared(metric).title} ({better} is better)", ""]
    scales = sorted({key[0].rsplit(" ", 1)[-1] for key in table})
    for scale in scales:  # neither the Holm families nor the aggregates mix network sizes
        sub = {k: v for k, v in table.items() if k[0].endswith(f" {scale}")}
        learners = [x for x in _learners([r for r in records if r["env"].endswith(f" {scale}")]) if x != BASELINE]
        if len(scales) > 1:
            lines += [f"Members of {scale}:", ""]
        lines += _paired_table(sub, learners, metric)
        if aggregates:
            lines += aggregate_lines(sub, learners, higher, metric)
    return "\n".join(lines)


def _paired_table(table: dict, learners: list[str], metric: str) -> list[str]:
    rows: list[tuple[list[str], list[tuple[float, float, float, float, int]]]] = []
    pvals: list[float] = []
    for cell, by_learner in table.items():
        base = list(by_learner.get(BASELINE, {}).values())
        head = [f"{cell[0]}", f"{cell[1]}", f"{cell[2]}", fmt(float(np.mean(base)) if base else math.nan)]
        stats_of = []
        for learner in learners:
            d = difference(by_learner, learner)
            mean, lo, hi, p = paired_stats(d, stream(metric, *cell, learner))
            pvals.append(p)
            stats_of.append((mean, lo, hi, p, len(d)))
        rows.append((head, stats_of))
    adjusted = iter(holm(pvals))
    tested = sum(math.isfinite(p) for p in pvals)
    columns = ["env", "labels", "teacher", "PEBBLE", *learners, "n"]  # as many in the header as in every row
    lines = ["Each learner minus PEBBLE, paired by seed: mean [95% bootstrap CI] (Wilcoxon p; Holm-adjusted "
             f"over the {tested} comparisons of this table); n seeds per cell in the last column.", "",
             "| " + " | ".join(columns) + " |", "|---" * len(columns) + "|"]
    for head, stats_of in rows:
        cells, n = [], 0
        for mean, lo, hi, p, count in stats_of:
            cells.append(paired_text(mean, lo, hi, p, next(adjusted)))
            n = max(n, count)
        lines.append("| " + " | ".join(head + cells) + f" | {n} |")
    return lines + ["", "**Bold**: Holm-adjusted p < 0.05.", ""]


def aggregate_lines(table: dict, learners: list[str], higher: bool, metric: str) -> list[str]:
    """rliable's aggregates over the corrupted cells (each cell a task, resampled within itself)."""
    sign = 1.0 if higher else -1.0
    out = ["Over all cells with corrupted labels (teacher other than oracle), each cell a stratum (eval.stats, "
           "rliable's definitions): the IQM of the paired improvement over PEBBLE (sign flipped for lower-is-better "
           "metrics, so positive is better) and the probability of improvement P(learner better than PEBBLE), "
           f"95% stratified bootstrap CIs ({STRATIFIED_RESAMPLES} resamples).", "",
           "| learner | cells | IQM improvement [95% CI] | P(improvement) [95% CI] |", "|---|---|---|---|"]
    keys = [key for key in table if key[2] != "oracle"]
    for learner in learners:
        cells = [k for k in keys if learner in table[k] and BASELINE in table[k]]
        diffs = [sign * difference(table[k], learner) for k in cells]
        ours = [np.array(list(table[k][learner].values())) for k in cells]
        base = [np.array(list(table[k][BASELINE].values())) for k in cells]
        if not cells:
            continue
        i = iqm_over_tasks(diffs)
        i_lo, i_hi = stratified_bootstrap_ci(iqm_over_tasks, [diffs], STRATIFIED_RESAMPLES, 0.95,
                                             stream(metric, learner, "iqm"))

        def poi(x, y):
            return probability_of_improvement(x, y, lower_is_better=not higher)

        p = poi(ours, base)
        p_lo, p_hi = stratified_bootstrap_ci(poi, [ours, base], STRATIFIED_RESAMPLES, 0.95,
                                             stream(metric, learner, "probability of improvement"))
        out.append(f"| {learner} | {len(cells)} | {fmt(i, 4)} [{fmt(i_lo, 4)}, {fmt(i_hi, 4)}] | "
                   f"{fmt(p, 2)} [{fmt(p_lo, 2)}, {fmt(p_hi, 2)}] |")
    if len(out) == 4:  # no learner beside PEBBLE in a corrupted cell: a sentence, not an empty table
        out[2:] = ["No learner other than PEBBLE ran on a cell with corrupted labels: nothing to aggregate."]
    return out + [""]


def noise_records_of(noise: list[dict], records: list[dict]) -> list[dict]:
    """The noise sweep's cells, and the headline grids' cells they pair with (the same task, network
    size, labels and teacher family, a noise level the sweep did not run, a learner it did), ordered
    by task, then noise level: the sweep runs the levels around the headline's, on the same seeds."""
    def family(r: dict) -> tuple:
        parsed = teacher_eps(r["teacher"])
        return (r["env"], r["n"], parsed[0] if parsed else r["teacher"])

    def order(r: dict) -> tuple:
        parsed = teacher_eps(r["teacher"])
        return (*family(r), parsed[1] if parsed else math.inf)

    learners = {r["learner"] for r in noise}
    families = {family(r) for r in noise if teacher_eps(r["teacher"])}
    levels = {(r["env"], r["n"], r["teacher"]) for r in noise}
    extra = [r for r in records if r["learner"] in learners and teacher_eps(r["teacher"]) and family(r) in families
             and (r["env"], r["n"], r["teacher"]) not in levels]
    return sorted(noise + extra, key=order)


def noise_section(records: list[dict]) -> str:
    """The noise sweep: each noise level a row, each metric of the noise figure a table of its own
    (each its own Holm family, apart from the headline tables)."""
    parts = ["## The noise sweep", "",
             "The noise sweep's logs (`--noise`), with the headline grids' cells at the noise level they share "
             "(the same seeds, datasets and settings, so the levels are paired). Its figure is `noise.png` below.", ""]
    for metric in NOISE_METRICS:
        parts.append(metric_section(records, metric, declared(metric).short + ", by noise level", aggregates=False))
    return "\n".join(parts)


def learner_table(intro: list[str], learners: list[str], rows: dict[tuple, dict[str, str]]) -> str:
    """A table with one row per (env, labels, teacher) cell and one column per learner; ``rows`` holds
    each cell's text per learner, ``intro`` the heading lines above it."""
    lines = intro + ["| env | labels | teacher | " + " | ".join(learners) + " |", "|---" * (3 + len(learners)) + "|"]
    for cell, by in rows.items():
        lines.append(f"| {cell[0]} | {cell[1]} | {cell[2]} | " + " | ".join(by[x] for x in learners) + " |")
    return "\n".join(lines) + "\n"


MEMORISED = 0.8
"""The regime the benchmark at the paper's scale asks for: PEBBLE's final memorized_frac at least this
in every corrupted cell."""


def epochs_to_memorise(record: dict, level: float = MEMORISED) -> float:
    """The epoch by which a cell's memorized_frac first reached ``level``, read from its ten-point
    curve (``memorized_frac_at_01`` .. ``_10``: the last measurement at or before each tenth of the
    ``epochs`` it ran), so a bound with a tenth of the run's resolution; NaN if it never did."""
    epochs = float(record.get("epochs", math.nan))
    for i in range(1, 11):
        if float(record.get(f"memorized_frac_at_{i:02d}", math.nan)) >= level and math.isfinite(epochs):
            return float(math.ceil(i * epochs / 10))
    return math.nan


def memorisation_section(records: list[dict]) -> str:
    learners = _learners(records)
    rows: dict[tuple, dict[str, str]] = {}
    reached: dict[tuple, str] = {}
    for cell, by in paired(records, "memorized_frac").items():
        rows[cell] = {}
        for learner in learners:
            v = list(by.get(learner, {}).values())
            rows[cell][learner] = f"{fmt(float(np.mean(v)) if v else math.nan, 2)} [{fmt(min(v) if v else math.nan, 2)}]"
        pebble = [r for r in records if (r["env"], r["n"], r["teacher"]) == cell and r["learner"] == "pebble"]
        bounds = np.array([epochs_to_memorise(r) for r in pebble])
        ok = bounds[np.isfinite(bounds)]
        reached[cell] = (f"{len(ok)} of {len(bounds)}" + (f", by epoch {int(np.median(ok))} [{int(ok.max())}]" if len(ok) else "")
                         if len(bounds) else "–")
    for cell in rows:
        rows[cell]["PEBBLE at 0.8"] = reached[cell]
    return learner_table(["### Memorisation: share of corrupted training labels the ensemble agrees with, final epoch", "",
                          "Mean over seeds (minimum over seeds in brackets). The regime check at the paper's "
                          f"scale (3x256): PEBBLE's final memorized_frac at least {MEMORISED} in every corrupted "
                          f"cell. The last column: on how many seeds PEBBLE's memorized_frac reached {MEMORISED}, "
                          "and by which epoch (median [latest] over those seeds; read from the cell's ten-point "
                          "curve, so a bound at a tenth of the run's resolution). With 100 labels an epoch is "
                          "one step (90 training pairs, batch 128).", ""],
                         [*learners, "PEBBLE at 0.8"], rows)


def checkpoint_section(records: list[dict], metric: str = "spearman_episode") -> str:
    learners = _learners(records)
    cells: dict[tuple, dict[str, list[tuple[float, ...]]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        values = tuple(float(r.get(k, math.nan)) for k in (f"early_{metric}", f"middle_{metric}", metric))
        cells[(r["env"], r["n"], r["teacher"])][r["learner"]].append(values)
    rows: dict[tuple, dict[str, str]] = {}
    for cell, by in cells.items():
        rows[cell] = {}
        for learner in learners:
            v = np.array(by.get(learner, [(math.nan,) * 3]))
            e, m, f = np.nanmean(v, axis=0) if np.isfinite(v).any() else (math.nan,) * 3
            rows[cell][learner] = f"{fmt(e)} / {fmt(m)} / {fmt(f)}"
    return learner_table([f"### Early, middle and final checkpoints ({metric}, mean over seeds)", "",
                          "Early and middle: the snapshots after 1/4 and 1/2 of the epochs. A fall from early to "
                          "final is the cost of fitting the corrupted labels.", ""], learners, rows)


def cost_section(records: list[dict]) -> str:
    by_grid: dict[str, list[float]] = defaultdict(list)
    for r in records:
        by_grid[r["grid"]].append(r["wall_s"])
    lines = ["### Cells run and their wall time", "", "| grid | cells done | total wall time (h) | median cell (s) |",
             "|---|---|---|---|"]
    for grid, walls in by_grid.items():
        lines.append(f"| {grid} | {len(walls)} | {sum(walls) / 3600:.2f} | {np.median(walls):.1f} |")
    return "\n".join(lines + ["", machines_text([r["cpu"] for r in records])]) + "\n"


POLICY_METRICS = (("spearman_episode", 3), ("policy_score", 1), ("policy_return", 1))
"""The columns of the policy section (key, decimals): the reward's ranking, then what it trained."""


def policy_section(records: list[dict]) -> str:
    """Do a learner's gains in ranking carry into the policy its reward trains? Per (env, labels,
    teacher) cell of a policy grid: each metric's mean per learner, and each learner minus PEBBLE
    paired by seed (mean [95% bootstrap CI], Wilcoxon p, Holm over the table's comparisons); then
    the rank correlation between Spearman and policy score over every cell run."""
    learners = _learners(records)
    others = [x for x in learners if x != BASELINE]
    tables = {key: paired(records, key) for key, _ in POLICY_METRICS}
    cells = list(tables["policy_score"])
    lines = ["## What the reward trains: IQL on the pool relabelled by the learned reward", "",
             "`reward-eval policy` (docs/evaluation.md) on every cell's reward: the score is 100 x (R - R_random) / "
             "(R_best - R_random) with R the deterministic policy's mean return over 10 fixed-seed episodes, "
             "after the grid's IQL updates. Mean over seeds per learner, then each learner minus PEBBLE paired by "
             "seed: mean [95% bootstrap CI] (Wilcoxon p; Holm-adjusted over the comparisons of this table).", ""]
    if not cells:
        return "\n".join(lines + ["No finished cell reports a policy score.", ""])
    lines += ["| env | labels | teacher | learner | seeds | " + " | ".join(declared(k).short for k, _ in POLICY_METRICS) + " | "
              + " | ".join(f"{declared(k).short} minus PEBBLE" for k, _ in POLICY_METRICS) + " |",
              "|---" * (5 + 2 * len(POLICY_METRICS)) + "|"]
    rows, pvals = [], []
    for cell in cells:
        for learner in learners:
            means, diffs = [], []
            for key, _ in POLICY_METRICS:
                v = list(tables[key].get(cell, {}).get(learner, {}).values())
                means.append(float(np.mean(v)) if v else math.nan)
                if learner != BASELINE:
                    diffs.append(paired_stats(difference(tables[key].get(cell, {}), learner),
                                              stream("policy", key, *cell, learner)))
                    pvals.append(diffs[-1][-1])
            seeds = len(tables["policy_score"][cell].get(learner, {}))
            rows.append((cell, learner, seeds, means, diffs))
    adjusted = iter(holm(pvals))
    for cell, learner, seeds, means, diffs in rows:
        shown = [paired_text(*d, next(adjusted), k) for d, (_, k) in zip(diffs, POLICY_METRICS)]
        shown = shown or ["(baseline)"] * len(POLICY_METRICS)
        lines.append(f"| {cell[0]} | {cell[1]} | {cell[2]} | {learner} | {seeds} | "
                     + " | ".join(fmt(m, k) for m, (_, k) in zip(means, POLICY_METRICS)) + " | "
                     + " | ".join(shown) + " |")
    lines += ["", "**Bold**: Holm-adjusted p < 0.05.", ""]
    both = [(r["spearman_episode"], r["policy_score"]) for r in records
            if all(isinstance(r.get(k), (int, float)) and math.isfinite(r[k]) for k in ("spearman_episode", "policy_score"))]
    if len(both) >= 3:
        rho, p = stats.spearmanr(*zip(*both))
        lines += [f"Over the {len(both)} cells run (every learner and seed), the rank correlation between the reward's "
                  f"Spearman and its policy's score is {fmt(float(rho), 3)} ({p_text(float(p))}).", ""]
    if others and all(len(tables["policy_score"][c].get(x, {})) < 2 for c in cells for x in others):
        lines += ["Fewer than two paired seeds per learner so far: no interval yet.", ""]
    return "\n".join(lines + [machines_text([r["cpu"] for r in records]), ""])


FIGURES = ("memorized_frac.png", "paired_spearman_episode.png", "noise.png")
NOISE_METRICS = ("spearman_episode", "accuracy_oracle", "ece")
"""The panels of the noise figure and the tables of the noise section."""


def teacher_eps(teacher: str) -> tuple[str, float] | None:
    """``"mistake,eps=0.2"`` -> ("mistake", 0.2); None for a teacher spec without an eps."""
    name, *options = [part.strip() for part in str(teacher).split(",")]
    rest = [o for o in options if not o.startswith("eps=")]
    eps = [o.split("=", 1)[1] for o in options if o.startswith("eps=")]
    if len(eps) != 1:
        return None
    try:
        return ",".join([name, *rest]), float(eps[0])
    except ValueError:
        return None


def plot_noise(records: list[dict], out: Path, force: bool = False) -> list[Path]:
    """Spearman, oracle accuracy and ECE against the teacher's eps, one row per (task, teacher) with at
    least three noise levels, one line per learner: mean over seeds with its 95% bootstrap CI (the
    paper's Figure 11, offline)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple, dict[str, dict[float, list[dict]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in records:
        parsed = teacher_eps(r["teacher"])
        if parsed is not None:
            groups[(r["env"], r["n"], parsed[0])][r["learner"]][parsed[1]].append(r)
    rows_of = [(k, v) for k, v in groups.items() if len({e for by in v.values() for e in by}) >= 3]
    if not rows_of:
        return []
    learners = _learners(records)
    fig, axes = plt.subplots(len(rows_of), len(NOISE_METRICS), figsize=(4.2 * len(NOISE_METRICS), 3.2 * len(rows_of)),
                             squeeze=False)
    for row, ((env, n, family), by_learner) in zip(axes, rows_of):
        for ax, metric in zip(row, NOISE_METRICS):
            label = declared(metric).short + (" (lower is better)" if declared(metric).lower_is_better else "")
            for learner in [x for x in learners if x in by_learner]:
                levels = sorted(by_learner[learner])
                stats_at = []
                for eps in levels:
                    v = np.array([float(r.get(metric, math.nan)) for r in by_learner[learner][eps]])
                    v = v[np.isfinite(v)]
                    lo, hi = bootstrap_ci(v, stream("noise figure", metric, env, n, family, learner, eps))
                    stats_at.append((float(v.mean()) if len(v) else math.nan, lo, hi))
                color = f"C{learners.index(learner) % 10}"
                ax.plot(levels, [m for m, _, _ in stats_at], marker="o", markersize=3, color=color, label=learner)
                lo_hi = [(lo, hi) for _, lo, hi in stats_at]
                if all(math.isfinite(a) and math.isfinite(b) for a, b in lo_hi):
                    ax.fill_between(levels, [a for a, _ in lo_hi], [b for _, b in lo_hi], color=color, alpha=0.15)
            ax.set_title(f"{env}, {n} labels, {family}", fontsize=9)
            ax.set_xlabel("teacher eps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=6)
    return [save_figure(fig, out / FIGURES[2], force, dpi=110, crop=False)]


def plot_memorisation(records: list[dict], out: Path, force: bool = False) -> list[Path]:
    """memorized_frac against training progress, one panel per (env, teacher) with corrupted labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    learners = _learners(records)
    cells = sorted({(r["env"], r["n"], r["teacher"]) for r in records if r["teacher"] != "oracle"})
    if not cells:
        return []
    cols = min(4, len(cells))
    rows = math.ceil(len(cells) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False, sharey=True)
    x = np.arange(1, 11) / 10
    for ax, cell in zip(axes.flat, cells):
        for learner in learners:
            curves = np.array([[r.get(f"memorized_frac_at_{i:02d}", math.nan) for i in range(1, 11)]
                               for r in records if (r["env"], r["n"], r["teacher"]) == cell and r["learner"] == learner],
                              dtype=float)
            if len(curves) and np.isfinite(curves).any():
                # one colour per learner across panels, so panels with fewer learners read the same
                ax.plot(x, np.nanmean(curves, axis=0), marker=".", label=learner, color=f"C{learners.index(learner) % 10}")
        ax.set_title(f"{cell[0]}, {cell[1]} labels, {cell[2]}", fontsize=9)
        ax.set_xlabel("fraction of training")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=6)
    for ax in axes.flat[len(cells):]:
        ax.axis("off")
    axes[0, 0].set_ylabel("memorized_frac")
    return [save_figure(fig, out / FIGURES[0], force, dpi=110, crop=False)]


def plot_differences(records: list[dict], out: Path, force: bool = False) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metric = "spearman_episode"
    table = paired(records, metric)
    learners = [x for x in _learners(records) if x != BASELINE]
    cells = list(table)
    if not cells or not learners:
        return []
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(cells)), 4))
    width = 0.8 / len(learners)
    for j, learner in enumerate(learners):
        means, los, his = [], [], []
        for cell in cells:
            d = difference(table[cell], learner)
            lo, hi = bootstrap_ci(d, stream("difference figure", metric, *cell, learner))
            m = d.mean() if len(d) else math.nan
            means.append(m)
            los.append(m - lo if math.isfinite(lo) else 0)
            his.append(hi - m if math.isfinite(hi) else 0)
        ax.bar(np.arange(len(cells)) + j * width, means, width, yerr=[los, his], capsize=2, label=learner)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(cells)) + 0.4 - width / 2)
    ax.set_xticklabels([f"{c[0]}\n{c[2]}" for c in cells], fontsize=7)
    ax.set_ylabel(f"{metric}: learner - PEBBLE")
    # Above the axes, so that it never hides a bar.
    ax.legend(fontsize=7, ncol=4, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    return [save_figure(fig, out / FIGURES[1], force, dpi=110, crop=False)]


def write_report(logs: Sequence[Path], out: Path, figures: Path, notes: Path | None, command: str,
                 force: bool = False, policy: Sequence[Path] = (), noise: Sequence[Path] = ()) -> Path:
    for target in [out] + [figures / name for name in FIGURES]:
        check_writable(target, force)
    if notes is not None and not notes.is_file():
        raise PrefDataError(f"{notes}: no such notes file")
    records = robustness_rows(logs)
    if not records:
        raise PrefDataError("robustness report: no finished cells in " + ", ".join(map(str, logs)))
    policy_records = robustness_rows(policy) if policy else []
    noise_cells = robustness_rows(noise) if noise else []
    noise_records = noise_records_of(noise_cells, records)
    figures.mkdir(parents=True, exist_ok=True)
    pictures = (plot_memorisation(records, figures, force) + plot_differences(records, figures, force)
                + plot_noise(noise_records or records, figures, force))
    parts = ["# Robustness of reward learners to corrupted preferences, offline", "",
             f"Written by `{command}` from {', '.join(f'`{p}`' for p in [*logs, *noise, *policy])} "
             f"({len(records) + len(policy_records) + len(noise_cells)} finished cells). "
             "Every number is measured; regenerate with the same command.", ""]
    if notes is not None:
        parts += [notes.read_text().rstrip(), ""]
    parts += ["## Tables", "", cost_section(records + noise_cells), memorisation_section(records + noise_cells)]
    for key in METRICS:
        if any(math.isfinite(float(r.get(key, math.nan))) for r in records):
            parts.append(metric_section(records, key))
    parts.append(checkpoint_section(records))
    if noise:
        parts.append(noise_section(noise_records))
    if policy:
        parts.append(policy_section(policy_records))
    parts += ["## Figures", ""] + [f"![{p.stem}]({os.path.relpath(p, out.parent)})" for p in pictures]
    with atomic_path(out, force) as tmp:
        Path(tmp).write_text("\n".join(parts) + "\n")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.reports.robustness", description=__doc__.split("\n")[0],
        epilog=example("python -m bench.reports.robustness docs/results/robustness-walker/results.jsonl "
                       "--out /tmp/results.md --figures /tmp/figures"))
    parser.add_argument("logs", nargs="+", type=Path, help="results.jsonl of robustness sweeps")
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"), help="the report (default: docs/results.md)")
    parser.add_argument("--figures", type=Path, default=Path("docs/figures/robustness"), help="folder of the figures")
    parser.add_argument("--notes", type=Path, default=None, help="markdown placed before the tables (the reading)")
    parser.add_argument("--policy", type=Path, action="append", default=[],
                        help="results.jsonl of a grid with a [policy] table, reported in its own section (repeatable)")
    parser.add_argument("--noise", type=Path, action="append", default=[],
                        help="results.jsonl of a noise sweep (more noise levels of a headline cell, the same seeds): "
                             "its own tables, each level paired with the headline's, and the noise figure (repeatable)")
    parser.add_argument("--force", action="store_true", help="replace an existing report and figures")

    def run(args: argparse.Namespace) -> int:
        command = " ".join([parser.prog, shlex.join(sys.argv[1:] if argv is None else list(argv))])
        write_report(args.logs, args.out, args.figures, args.notes, command, args.force, args.policy, args.noise)
        print(args.out)
        return 0

    parser.set_defaults(func=run)
    return run_cli(parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
