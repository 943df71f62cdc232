"""The report of the online benchmark grids (``cell = "bench.cells.online"``): learning curves of the
true evaluation return with 95% CIs over seeds, and a table of final returns with paired
differences against a reference setting.

    python -m bench.reports.online runs/sweeps/figure2-walker/results.jsonl \\
        --out docs/results/online/figure2-walker.md --figure docs/figures/online/figure2-walker.png \\
        --reference "learner=pebble"

A setting is a cell's grid axes other than its seed (``learner=mcp``, ``baseline=sac``,
``pool_queries=0.5``), prefixed by the grid's name when several logs are read. Every interval is a
percentile bootstrap of the mean over seeds (10000 resamples, seeded); differences against the
reference are paired by seed, with Wilcoxon's signed-rank p and Holm's adjustment over the table, and
a t interval beside the bootstrap one (with five seeds a percentile bootstrap covers less than its
95%).

Also, where the cells record them: the labels each setting spent (offline, the reward's dataset;
online, the queries asked), the curves against online labels (``--labels-figure``), and, for runs
that start from an offline policy (``initial_return``), the no-collapse check: after the first
``COLLAPSE_AFTER`` online steps the mean return over seeds never below ``COLLAPSE_MEAN`` of the mean
initial return, and no seed below ``COLLAPSE_SEED`` of its own.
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

from eval.plots import save_figure
from eval.results_log import done_records, fmt, machines_text
from eval.stats import bootstrap_ci, holm, wilcoxon_p
from prefdata.common.atomic import atomic_path, check_writable
from prefdata.common.cli import example, run_cli
from prefdata.common.errors import PrefDataError

_HIDDEN_AXES = ("seed", "data_seed", "dataset")
COLLAPSE_AFTER, COLLAPSE_MEAN, COLLAPSE_SEED = 20_000, 0.8, 0.6
"""The no-collapse check of a run from an offline policy: evaluations at or after this step, the
seeds' mean against this share of the mean initial return, each seed against this share of its own."""


def online_rows(paths: Sequence[Path]) -> list[dict]:
    """The finished cells: setting, seed, metrics, and the curve as {step: return}."""
    out = []
    for path, r in done_records(paths):
        axes = {k: v for k, v in r["axes"].items() if k not in _HIDDEN_AXES}
        name = ", ".join(f"{k}={v}" for k, v in axes.items()) or "default"
        if len(paths) > 1:
            name = f"{path.parent.name}: {name}"
        m = r["metrics"]
        curve = {int(k.rsplit("_", 1)[1]): float(v) for k, v in m.items() if k.startswith("return_at_")}
        asked = {int(k.rsplit("_", 1)[1]): float(v) for k, v in m.items() if k.startswith("queries_at_")}
        out.append({"setting": name, "seed": int(r["axes"]["seed"]), "metrics": m, "curve": curve,
                    "queries": asked, "cpu": r.get("cpu")})
    return out


def mean_ci(x: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    """Mean and its 95% percentile-bootstrap interval (NaN bounds under two values)."""
    x = np.asarray(x, float)
    if len(x) == 0:
        return math.nan, math.nan, math.nan
    return (float(x.mean()), *bootstrap_ci(x, rng))


def _finish(fig, ax, out: Path, xlabel: str, title: str) -> Path:
    """Label, title and write a curve figure (check_writable ran before any work)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("true evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    out.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, out, force=True, dpi=100, crop=False)


def t_ci(d: np.ndarray) -> tuple[float, float]:
    """The 95% t interval of a mean (NaN under two values)."""
    d = np.asarray(d, float)
    if len(d) < 2:
        return math.nan, math.nan
    from scipy.stats import t

    half = float(t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))
    return float(d.mean()) - half, float(d.mean()) + half


def collapse(seeds: dict[int, dict]) -> dict | None:
    """The no-collapse check (module docstring) of one setting: None for runs from scratch (no cell
    records an initial return); ``{"na": reason}`` where it cannot be read. The mean over seeds is
    taken at the evaluations every seed has from ``COLLAPSE_AFTER`` on, each seed at all of its own."""
    initial = {s: r["metrics"].get("initial_return") for s, r in seeds.items()}
    if all(v is None for v in initial.values()):
        return None
    if not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in initial.values()):
        return {"na": "an initial return is missing or not positive"}
    own = {seed: [s for s in sorted(r["curve"]) if s >= COLLAPSE_AFTER] for seed, r in seeds.items()}
    shared = sorted(set.intersection(*(set(v) for v in own.values())))
    if not shared:
        return {"na": f"no evaluation from step {COLLAPSE_AFTER} on that every seed has"}
    base = float(np.mean(list(initial.values())))
    mean_ratio = {s: float(np.mean([r["curve"][s] for r in seeds.values()])) / base for s in shared}
    seed_ratio = {(seed, s): seeds[seed]["curve"][s] / float(initial[seed]) for seed, steps in own.items() for s in steps}
    worst_step = min(mean_ratio, key=lambda s: mean_ratio[s])
    (worst_seed, worst_seed_step) = min(seed_ratio, key=lambda k: seed_ratio[k])
    return {"initial": base, "steps": len(shared), "mean_ratio": mean_ratio[worst_step], "mean_step": worst_step,
            "seed_ratio": seed_ratio[(worst_seed, worst_seed_step)], "seed": worst_seed, "seed_step": worst_seed_step,
            "met": mean_ratio[worst_step] >= COLLAPSE_MEAN and seed_ratio[(worst_seed, worst_seed_step)] >= COLLAPSE_SEED}


def plot_labels(table: dict[str, dict[int, dict]], out: Path, title: str, show: dict[str, str]) -> Path:
    """The true return against the online labels asked by each evaluation, mean over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, seeds in table.items():
        steps = sorted(set.intersection(*(set(r["curve"]) & set(r["queries"]) for r in seeds.values())))
        if not steps:
            continue
        x = [float(np.mean([r["queries"][s] for r in seeds.values()])) for s in steps]
        y = [float(np.mean([r["curve"][s] for r in seeds.values()])) for s in steps]
        offline = float(np.mean([r["metrics"].get("offline_labels", 0.0) for r in seeds.values()]))
        label = f"{show[name]} ({len(seeds)} seeds" + (f", {offline:.0f} offline labels before" if offline else "") + ")"
        ax.plot(x, y, marker="o", markersize=3, label=label)
    return _finish(fig, ax, out, "online labels asked", title)


def by_setting(records: list[dict]) -> dict[str, dict[int, dict]]:
    table: dict[str, dict[int, dict]] = defaultdict(dict)
    for r in records:
        table[r["setting"]][r["seed"]] = r
    return table


def plot(table: dict[str, dict[int, dict]], out: Path, title: str, rng: np.random.Generator,
         show: dict[str, str]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, seeds in table.items():
        steps = sorted(set.intersection(*(set(r["curve"]) for r in seeds.values())))
        stats = [mean_ci(np.array([r["curve"][s] for r in seeds.values()]), rng) for s in steps]
        mean = [m for m, _, _ in stats]
        line, = ax.plot(steps, mean, marker="o", markersize=3, label=f"{show[name]} ({len(seeds)} seeds)")
        lo, hi = [a for _, a, _ in stats], [b for _, _, b in stats]
        if all(math.isfinite(v) for v in lo + hi):
            ax.fill_between(steps, lo, hi, color=line.get_color(), alpha=0.2)
    return _finish(fig, ax, out, "environment steps", title)


def select(table: dict[str, dict[int, dict]], only: Sequence[str] | None, reference: str | None,
           names: dict[str, str]) -> dict[str, dict[int, dict]]:
    """The settings ``--only`` keeps, in its order (all without it), each setting the options name checked."""
    for flag, settings in (("--only", list(only or [])), ("--reference", [reference] if reference else []),
                           ("--name", list(names))):
        for setting in settings:
            if setting not in table:
                raise PrefDataError(f"{flag} {setting!r} is not a setting of these logs; they have: " + ", ".join(table))
    if not only:
        return table
    if reference is not None and reference not in only:
        raise PrefDataError(f"--reference {reference!r} is left out by --only; add it: --only {shlex.quote(reference)}")
    return {setting: table[setting] for setting in dict.fromkeys(only)}


def curve_table(table: dict[str, dict[int, dict]], show: dict[str, str], rng: np.random.Generator) -> list[str]:
    """The learning curves as numbers: the mean true return [95% CI] at every evaluation step the
    seeds of a setting share."""
    steps = sorted(set().union(*(set(r["curve"]) for seeds in table.values() for r in seeds.values())))
    lines = ["", "True evaluation return at each evaluation, mean over seeds [95% CI]:", "",
             "| steps | " + " | ".join(show[name] for name in table) + " |", "|---:|" + "---|" * len(table)]
    for step in steps:
        cells = []
        for seeds in table.values():
            values = [r["curve"][step] for r in seeds.values() if step in r["curve"]]
            if len(values) < len(seeds):
                cells.append("–")
                continue
            m, lo, hi = mean_ci(np.array(values), rng)
            cells.append(f"{fmt(m, 1)} [{fmt(lo, 1)}, {fmt(hi, 1)}]")
        lines.append(f"| {step} | " + " | ".join(cells) + " |")
    return lines


def budget_tables(table: dict[str, dict[int, dict]], show: dict[str, str]) -> list[str]:
    """The labels each setting spent, and the no-collapse check of the runs from an offline policy."""
    lines: list[str] = []
    spent = {name: seeds for name, seeds in table.items() if all("labels" in r["metrics"] for r in seeds.values())}
    if spent:
        lines += ["", "Labels a run spent, mean over seeds: offline (the reward's dataset, before the first online step) "
                  "and online (queries asked, skipped ones included, as the budget counts them); both count toward "
                  "the budget.", "", "| setting | offline | online | in all |", "|---|---:|---:|---:|"]
        for name, seeds in spent.items():
            off = float(np.mean([r["metrics"].get("offline_labels", 0.0) for r in seeds.values()]))
            on = float(np.mean([r["metrics"].get("queries", r["metrics"]["labels"]) for r in seeds.values()]))
            lines.append(f"| {show[name]} | {fmt(off, 0)} | {fmt(on, 0)} | {fmt(off + on, 0)} |")
    checks = {name: c for name, seeds in table.items() if (c := collapse(seeds)) is not None}
    if checks:
        lines += ["", f"No collapse, for runs from an offline policy: at every evaluation from step {COLLAPSE_AFTER} on, "
                  f"the mean return over seeds at least {COLLAPSE_MEAN:.0%} of the mean initial return, and no seed "
                  f"below {COLLAPSE_SEED:.0%} of its own.", "",
                  "| setting | initial return | lowest mean / initial (step) | lowest seed / its initial (seed, step) "
                  "| met |", "|---|---:|---:|---:|---|"]
        for name, c in checks.items():
            if "na" in c:
                lines.append(f"| {show[name]} | - | - | - | not read: {c['na']} |")
                continue
            lines.append(f"| {show[name]} | {fmt(c['initial'], 1)} | {c['mean_ratio']:.0%} ({c['mean_step']}) | "
                         f"{c['seed_ratio']:.0%} (seed {c['seed']}, {c['seed_step']}) | {'yes' if c['met'] else 'no'} |")
    return lines


def write_report(logs: Sequence[Path], out: Path, figure: Path, reference: str | None, command: str,
                 force: bool = False, names: dict[str, str] | None = None,
                 only: Sequence[str] | None = None, labels_figure: Path | None = None) -> Path:
    """``names`` maps a setting (as the logs name it) to the name the report and the figure show;
    ``only`` keeps those settings (in that order), so one log gives several figures."""
    for target in (out, figure, *([labels_figure] if labels_figure is not None else [])):
        check_writable(target, force)
    records = online_rows(logs)
    if not records:
        raise PrefDataError("online report: no finished cells in " + ", ".join(map(str, logs)))
    names = dict(names or {})
    table = select(by_setting(records), only, reference, names)
    records = [r for seeds in table.values() for r in seeds.values()]
    show = {name: names.get(name, name) for name in table}
    rng = np.random.default_rng(0)
    plot(table, figure, ", ".join(p.parent.name for p in logs), rng, show)
    if labels_figure is not None:
        plot_labels(table, labels_figure, ", ".join(p.parent.name for p in logs), show)
    lines = ["# Online runs: true return over seeds", "",
             f"Written by `{command}` ({len(records)} finished cells). Intervals: 95% percentile bootstrap "
             "of the mean over seeds.", "",
             "| setting | seeds | final return | best return | wall time a cell (min) |", "|---|---:|---|---|---:|"]
    for name, seeds in table.items():
        final = mean_ci(np.array([r["metrics"]["final_return"] for r in seeds.values()]), rng)
        best = mean_ci(np.array([r["metrics"]["best_return"] for r in seeds.values()]), rng)
        wall = np.mean([r["metrics"].get("wall_s", math.nan) for r in seeds.values()]) / 60
        lines.append(f"| {show[name]} | {len(seeds)} | {fmt(final[0], 1)} [{fmt(final[1], 1)}, {fmt(final[2], 1)}] | "
                     f"{fmt(best[0], 1)} [{fmt(best[1], 1)}, {fmt(best[2], 1)}] | {fmt(wall, 1)} |")
    lines += curve_table(table, show, rng)
    lines += budget_tables(table, show)
    if reference is not None:
        rows, pvals = [], []
        for name, seeds in table.items():
            if name == reference:
                continue
            common = sorted(set(seeds) & set(table[reference]))
            d = np.array([seeds[s]["metrics"]["final_return"] - table[reference][s]["metrics"]["final_return"]
                          for s in common])
            p = wilcoxon_p(d)
            pvals.append(p)
            rows.append((name, mean_ci(d, rng), t_ci(d), p, len(d)))
        lines += ["", f"Final return minus `{show[reference]}`, paired by seed: mean [95% bootstrap CI] and the 95% t "
                  f"interval (Wilcoxon p; Holm-adjusted over the {len(pvals)} comparisons).", "",
                  "| setting | paired seeds | difference | t interval | p | Holm |", "|---|---:|---|---|---:|---:|"]
        for (name, (m, lo, hi), (tlo, thi), p, n), adj in zip(rows, holm(pvals)):
            lines.append(f"| {show[name]} | {n} | {fmt(m, 1)} [{fmt(lo, 1)}, {fmt(hi, 1)}] | [{fmt(tlo, 1)}, {fmt(thi, 1)}] "
                         f"| {fmt(p, 3)} | {fmt(adj, 3)} |")
    lines += ["", machines_text([r["cpu"] for r in records]),
              "", f"![learning curves]({os.path.relpath(figure, out.parent)})", ""]
    if labels_figure is not None:
        lines += [f"![return against online labels]({os.path.relpath(labels_figure, out.parent)})", ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out, force) as tmp:
        Path(tmp).write_text("\n".join(lines))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.reports.online", description=__doc__.split("\n\n")[0].replace("\n", " "),
        epilog=example("python -m bench.reports.online runs/sweeps/figure2-walker/results.jsonl "
                       "--out /tmp/online.md --figure /tmp/online.png --reference learner=pebble"))
    parser.add_argument("logs", nargs="+", type=Path, help="results.jsonl of online sweeps")
    parser.add_argument("--out", type=Path, required=True, help="the report (markdown)")
    parser.add_argument("--figure", type=Path, required=True, help="the learning curves (PNG)")
    parser.add_argument("--labels-figure", type=Path, default=None,
                        help="also the true return against the online labels asked (PNG)")
    parser.add_argument("--reference", default=None, help="the setting the others are compared with, paired by seed")
    parser.add_argument("--name", nargs=2, action="append", default=[], metavar=("SETTING", "NAME"),
                        help="show SETTING (as the logs name it) as NAME in the tables and the legend; repeatable")
    parser.add_argument("--only", action="append", default=[], metavar="SETTING",
                        help="report only SETTING (as the logs name it), in the order given; repeatable")
    parser.add_argument("--force", action="store_true", help="replace an existing report and figure")

    def run(args: argparse.Namespace) -> int:
        command = " ".join([parser.prog, shlex.join(sys.argv[1:] if argv is None else list(argv))])
        write_report(args.logs, args.out, args.figure, args.reference, command, args.force, dict(args.name),
                     args.only, args.labels_figure)
        print(args.out)
        return 0

    parser.set_defaults(func=run)
    return run_cli(parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
