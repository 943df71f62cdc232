"""The paper's robustness claim measured offline: PEBBLE vs MCP reward models under mistake labels.

For every env and seed one dataset is generated with a flawless teacher (mistake, eps 0) and
relabelled with eps 0.05, 0.1, 0.2 (``prefdata.relabel``: identical segments for every eps, and with
one teacher seed the pairs flipped at a small eps are also flipped at a larger one). On each of
those datasets a PEBBLE ensemble (``--mixup none``) and an MCP ensemble (beta 8 for DMControl and
synthetic, 0.5 for Meta-world) are trained with the same seed, split, initial weights, batch order
and iteration schedule, and evaluated with ``eval.evaluate`` on the dataset's held-out episodes.

Resumable: datasets on disk are reused, finished cells (one JSON line each in the results file) are
skipped, an interrupted training resumes from its last checkpoint. ``--workers N`` runs N
single-thread processes. ``--report`` writes docs/results.md and its figures from the results file.

    python benchmarks/robustness.py --envs synthetic --seeds 2 --out /tmp/pilot      # pilot
    python benchmarks/robustness.py --workers 1 > robustness.log 2>&1                 # the grid
    python benchmarks/robustness.py --report-only                                    # the report
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # single-thread workers, set before numpy/torch load
os.environ.setdefault("MKL_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from eval.results_log import append_line, finished_cells, fmt, load_results  # noqa: E402

BETA = {"walker": 8.0, "cheetah": 8.0, "quadruped": 8.0, "synthetic": 8.0}
"""MCP's beta per env (paper section 4): 8 for DMControl, 0.5 for every Meta-world task."""
METAWORLD_BETA = 0.5


@dataclass
class GridConfig:
    """The experiment grid and its CPU-sized budget."""

    envs: tuple[str, ...] = ("walker", "cheetah", "door-open")
    """Environments (``prefdata generate --env`` names)."""
    eps: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    """Mistake probabilities (appendix D.2)."""
    seeds: int = 5
    """Seeds 0..seeds-1; each seed has its own dataset (pool, held-out episodes, pairs) and training seed."""
    methods: tuple[str, ...] = ("pebble", "mcp")
    """'pebble' is --mixup none; 'mcp' is --mixup beta=B with the env's beta."""
    n_pairs: int = 500
    """Labelled pairs per dataset (uniformly sampled queries)."""
    pool_episodes: int = 20
    """Episodes the segment pool is cut from."""
    heldout: int = 100
    """Held-out episodes for evaluation (the paper's Figure 4 uses 100)."""
    hidden: int = 64
    """Reward MLP width (paper 256; CPU budget)."""
    layers: int = 3
    """Hidden layers (paper 3)."""
    members: int = 3
    """Ensemble members (paper 3)."""
    epochs: int = 50
    """Both methods run the fixed 'mcp' schedule: ceil(epochs * n_train / batch) iterations, no early stop."""
    batch: int = 128
    """Pairs per member per step (paper 128)."""
    eval_pairs: int = 2000
    """Fresh pairs from the held-out episodes for accuracy and calibration."""
    out: str = "benchmarks/robustness"
    """Folder for datasets, runs and the results file."""
    threads: int = 1
    """Torch threads per worker."""

    @property
    def results(self) -> Path:
        return Path(self.out) / "results.jsonl"


def beta_for(env: str) -> float:
    return BETA.get(env, METAWORLD_BETA)


def teacher_spec(eps: float) -> str:
    return f"mistake,eps_mistake={eps:g}"


def dataset_path(cfg: GridConfig, env: str, seed: int, eps: float) -> Path:
    return Path(cfg.out) / "datasets" / f"{env}-seed{seed}-eps{eps:g}.h5"


def cell_key(env: str, eps: float, seed: int, method: str) -> str:
    return f"{env}/eps={eps:g}/seed={seed}/{method}"


# ------------------------------------------------------------------------------------- work units

def make_datasets(cfg: GridConfig, env: str, seed: int) -> dict[str, Any]:
    """Generate the eps-0 dataset of (env, seed) and relabel it for the other eps (skipping files
    that exist; each file is written atomically)."""
    from prefdata.generate import GenerateConfig, generate
    from prefdata.relabel import relabel
    from prefdata.sources import resolve
    from prefdata.teachers import Annotator, parse_teacher

    t0 = time.perf_counter()
    base = dataset_path(cfg, env, seed, 0.0)
    if not base.exists():
        params = parse_teacher(teacher_spec(0.0))
        config = GenerateConfig(n_pairs=cfg.n_pairs, annotators=[Annotator(params.name, params)],
                                n_pool_episodes=cfg.pool_episodes, n_heldout=cfg.heldout, seed=seed,
                                command=f"benchmarks/robustness.py (generate {env} seed {seed})")
        generate(resolve(env), config, base)
    t_gen = time.perf_counter() - t0
    for eps in cfg.eps:
        path = dataset_path(cfg, env, seed, eps)
        if eps != 0.0 and not path.exists():
            params = parse_teacher(teacher_spec(eps))
            relabel(base, path, [Annotator(params.name, params)], seed=seed,
                    command=f"benchmarks/robustness.py (relabel {env} seed {seed} eps {eps:g})")
    return {"env": env, "seed": seed, "generate_seconds": t_gen, "seconds": time.perf_counter() - t0}


def train_and_evaluate(cfg: GridConfig, env: str, eps: float, seed: int, method: str) -> dict[str, Any]:
    """Train one reward model (resuming a killed run) and evaluate it on its dataset's held-out part."""
    import torch

    from eval.evaluation import EvalConfig, evaluate
    from prefdata.format import load
    from reward_learning import TrainConfig, train

    torch.set_num_threads(cfg.threads)
    data = dataset_path(cfg, env, seed, eps)
    mixup = "none" if method == "pebble" else f"beta={beta_for(env):g}"
    config = TrainConfig(hidden=cfg.hidden, layers=cfg.layers, members=cfg.members, batch=cfg.batch,
                         epochs=cfg.epochs, schedule="mcp", mixup=mixup, seed=seed, threads=cfg.threads,
                         command=f"benchmarks/robustness.py ({cell_key(env, eps, seed, method)})")
    run_dir = Path(cfg.out) / "runs" / f"{env}-seed{seed}-eps{eps:g}-{method}"
    t0 = time.perf_counter()
    train(data, config, run_dir, resume=run_dir.exists())
    t_train = time.perf_counter() - t0
    result = evaluate(run_dir, data, EvalConfig(n_pairs=cfg.eval_pairs))
    with load(data) as ds:
        result["train_corrupted_fraction"] = float(ds.table.corrupted.mean())
    result.update({"cell": cell_key(env, eps, seed, method), "grid_env": env, "eps": eps, "grid_seed": seed,
                   "grid_method": method, "train_seconds": t_train,
                   "eval_seconds": time.perf_counter() - t0 - t_train})
    return result


def _worker_init(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


# ------------------------------------------------------------------------------------- scheduling


def run_grid(cfg: GridConfig, workers: int, log) -> None:
    """Seed-major order, so that an interrupted grid holds complete seeds for every cell."""
    done = finished_cells(cfg.results)
    blocks = [(env, seed) for seed in range(cfg.seeds) for env in cfg.envs]
    cells = {b: [(b[0], eps, b[1], m) for eps in cfg.eps for m in cfg.methods
                 if cell_key(b[0], eps, b[1], m) not in done] for b in blocks}
    blocks = [b for b in blocks if cells[b]]
    total = sum(len(c) for c in cells.values())
    log(f"{total} cells to run ({len(done)} already done), {len(blocks)} dataset blocks, {workers} worker(s)")
    t0 = time.perf_counter()
    n_done = 0
    ready: list[tuple] = []
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=(cfg.threads,)) as pool:
        running: dict[Future, tuple] = {}
        while blocks or ready or running:
            while len(running) < workers and (ready or blocks):
                if ready:
                    cell = ready.pop(0)
                    running[pool.submit(train_and_evaluate, cfg, *cell)] = ("cell", cell)
                else:
                    block = blocks.pop(0)
                    running[pool.submit(make_datasets, cfg, *block)] = ("data", block)
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                kind, item = running.pop(fut)
                out = fut.result()
                if kind == "data":
                    log(f"datasets {item[0]} seed {item[1]} ready in {out['seconds']:.1f}s "
                        f"(generation {out['generate_seconds']:.1f}s)")
                    ready.extend(cells[item])
                    ready.sort(key=lambda c: (c[2], cfg.envs.index(c[0])))
                else:
                    append_line(cfg.results, out)
                    n_done += 1
                    elapsed = time.perf_counter() - t0
                    log(f"[{n_done}/{total}] {out['cell']}: spearman {out['spearman_episode']:.3f} "
                        f"acc_oracle {out['accuracy_oracle']:.3f} ece {out['ece']:.3f} "
                        f"(train {out['train_seconds']:.1f}s, eval {out['eval_seconds']:.1f}s; "
                        f"elapsed {elapsed / 60:.1f} min, ~{elapsed / n_done * (total - n_done) / 60:.1f} min left)")


# ------------------------------------------------------------------------------------------ report

REPORT_METRICS = ("spearman_episode", "accuracy_oracle", "ece", "ece_labels", "overconfidence", "nll", "spearman_step",
                  "accuracy_labels")


def _ci(s: dict) -> str:
    return f"[{fmt(s['ci_low'])}, {fmt(s['ci_high'])}]"


SUMMARY_METRICS = ("spearman_episode", "accuracy_oracle", "ece", "ece_labels")
HIGHER_BETTER = ("spearman_episode", "accuracy_oracle", "spearman_step", "accuracy_labels", "pearson_episode")


def paired_diffs(results: list[dict[str, Any]], metric: str, env: str | None) -> list[float]:
    """MCP minus PEBBLE per (env, eps > 0, seed) cell that has both runs."""
    cells: dict[tuple, dict[str, float]] = {}
    for r in results:
        if r["eps"] > 0 and (env is None or r["grid_env"] == env) and r.get(metric) is not None:
            cells.setdefault((r["grid_env"], r["eps"], r["grid_seed"]), {})[r["grid_method"]] = r[metric]
    return [c["mcp"] - c["pebble"] for _, c in sorted(cells.items()) if "mcp" in c and "pebble" in c]


def write_report(cfg: GridConfig, report: Path, fig_dir: Path, sessions: list[dict], argv: list[str]) -> None:
    from eval.calibration import signed_gap
    from eval.compare import CompareConfig, compare_results, summarize
    from eval.plots import grouped_bars, reliability_diagram

    results = load_results(cfg.results)
    for r in results:  # results written before the key existed: the same number from the stored bins
        rel = r["reliability"]
        r.setdefault("overconfidence", signed_gap(rel["confidence"], rel["accuracy"], rel["count"]))
    comparison = compare_results(results, CompareConfig(metrics=REPORT_METRICS, baseline="none"))
    groups = {(g["dataset"], g["method"]): g for g in comparison["groups"]}
    paired = {(p["dataset"], p["method"]): p for p in comparison["paired"]}
    envs = [e for e in cfg.envs if any(r["grid_env"] == e for r in results)]
    eps_list = sorted({r["eps"] for r in results})
    fig_dir.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(fig_dir, report.parent)

    def label(env: str, eps: float) -> str:
        return f"{env}/{teacher_spec(eps)}"

    def mcp_method(env: str) -> str:
        return f"beta={beta_for(env):g}"

    lines = ["# Robustness of learned rewards to mistake labels: PEBBLE vs MCP, offline", "",
             "Written by `benchmarks/robustness.py --report-only` from "
             f"`{cfg.results}` ({len(results)} evaluated runs). Everything below is measured; nothing is tuned "
             "for either method: both share dataset, seed, validation split, initial weights, batch order and "
             "iteration count, and differ only in the mixup term of the loss.", ""]
    lines += ["## Setup and CPU budget", "",
              f"- Datasets: envs {', '.join(envs)}; per seed one pool of {cfg.pool_episodes} episodes and "
              f"{cfg.heldout} held-out episodes from the env's source (the policy zoo for simulators), {cfg.n_pairs} uniformly sampled "
              "queries labelled by the mistake teacher with eps 0, then relabelled (`prefdata.relabel`) with "
              f"eps {', '.join(f'{e:g}' for e in cfg.eps if e)}: identical segments for every eps.",
              f"- Reward models (a CPU-sized budget, not the paper's): ensembles of {cfg.members} MLPs with "
              f"{cfg.layers} hidden layers of {cfg.hidden} (paper: 256), batch {cfg.batch}, Adam 3e-4, "
              f"validation fraction 0.1, the fixed schedule ceil({cfg.epochs} * n_train / {cfg.batch}) iterations "
              "for BOTH methods (no early stop), one CPU thread.",
              "- PEBBLE = `--mixup none`; MCP = `--mixup beta=B` with the paper's beta per domain ("
              + ", ".join(f"{env}: {beta_for(env):g}" for env in envs)
              + "), one lambda per batch and member, loss on original plus mixed pairs (Eq. 8).",
              f"- Evaluation (`eval.evaluate`): Spearman of predicted vs true return over the {cfg.heldout} "
              f"held-out episodes; accuracy and calibration on {cfg.eval_pairs} fresh pairs cut from the held-out "
              "episodes (oracle labels; ECE with 10 confidence bins over [0.5, 1]).",
              "- Aggregates over seeds: mean, sample std, IQM (25% trimmed mean), 95% percentile-bootstrap CI "
              "of the mean (scipy.stats.bootstrap, 10 000 resamples, seed 0). Paired: MCP minus PEBBLE on the "
              "same dataset and seed.",
              "- Differences from the paper: offline uniform queries instead of PEBBLE's online disagreement "
              "sampling; smaller networks and a fixed schedule; no policy learning (the reward is judged "
              "directly, as in the paper's Figure 4 and 16).", ""]
    lines += ["## Label noise actually present", "",
              "| env | eps | corrupted share of the training pairs (mean over seeds) | teacher vs true reward on the "
              "fresh evaluation pairs |", "|---|---|---|---|"]
    for env in envs:
        for eps in eps_list:
            rs = [r for r in results if r["grid_env"] == env and r["eps"] == eps]
            if rs:
                corrupted = np.mean([r.get("train_corrupted_fraction", math.nan) for r in rs])
                agree = np.mean([r.get("accuracy_labels_true_reward") or math.nan for r in rs])
                lines.append(f"| {env} | {eps:g} | {fmt(corrupted)} | {fmt(agree)} agree |")
    lines.append("")
    for metric, title, better in (("spearman_episode", "Spearman of episode returns (held-out)", "higher"),
                                  ("accuracy_oracle", "Pair accuracy against oracle labels (fresh held-out pairs)", "higher"),
                                  ("ece", "Expected calibration error against oracle labels", "lower"),
                                  ("ece_labels", "Expected calibration error against the teacher's (noisy) labels", "lower"),
                                  ("overconfidence", "Overconfidence against oracle labels: mean confidence "
                                   "minus accuracy (> 0 over-, < 0 underconfident)", "closer to 0"),
                                  ("nll", "NLL against oracle labels", "lower")):
        lines += [f"## {title} ({better} is better)", "",
                  "| env | eps | n | PEBBLE mean ± std | PEBBLE IQM | PEBBLE 95% CI | MCP mean ± std | MCP IQM | "
                  "MCP 95% CI | MCP − PEBBLE (paired) | 95% CI | MCP better in |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for env in envs:
            for eps in eps_list:
                d = label(env, eps)
                a, b = groups.get((d, "none")), groups.get((d, mcp_method(env)))
                p = paired.get((d, mcp_method(env)))
                if a is None and b is None:
                    continue
                sa = a["metrics"][metric] if a else None
                sb = b["metrics"][metric] if b else None
                sp = p["metrics"][metric] if p else None
                wins = "–"
                if sp and sp["n"] and better != "closer to 0":
                    v = np.asarray(sp["values"])
                    wins = f"{int(np.sum(v > 0 if better == 'higher' else v < 0))}/{len(v)}"
                cell = lambda s: (f"{fmt(s['mean'])} ± {fmt(s['std'])}", fmt(s["iqm"]), _ci(s)) if s else ("–",) * 3
                lines.append(f"| {env} | {eps:g} | {max(sa['n'] if sa else 0, sb['n'] if sb else 0)} | "
                             + " | ".join(cell(sa)) + " | " + " | ".join(cell(sb)) + " | "
                             + (f"{fmt(sp['mean'], 4)} | {_ci(sp)} | {wins}" if sp else "– | – | –") + " |")
        lines.append("")
    lines += ["## Summary: MCP − PEBBLE pooled over the corrupted settings (eps > 0)", "",
              "Paired differences of every (eps > 0, seed) cell of an env, and of all envs together; "
              "mean, 95% percentile-bootstrap CI, and in how many pairs MCP is better.", "",
              "| env | n | " + " | ".join(f"{m} (MCP − PEBBLE) | 95% CI | MCP better" for m in SUMMARY_METRICS) + " |",
              "|---|---|" + "---|---|---|" * len(SUMMARY_METRICS)]
    for env in [*envs, "all"]:
        row, n = [], 0
        for metric in SUMMARY_METRICS:
            diffs = paired_diffs(results, metric, None if env == "all" else env)
            s = summarize(diffs, CompareConfig())
            n = s["n"]
            better = np.sum(np.asarray(diffs) > 0) if metric in HIGHER_BETTER else np.sum(np.asarray(diffs) < 0)
            row += [fmt(s["mean"], 4), _ci(s), f"{int(better)}/{len(diffs)}"]
        if n:
            lines.append(f"| {env} | {n} | " + " | ".join(row) + " |")
    lines += ["", "## Findings per setting (computed from the paired differences)", ""]
    for metric, better in (("spearman_episode", "higher"), ("accuracy_oracle", "higher"), ("ece", "lower"),
                           ("ece_labels", "lower")):
        for env in envs:
            for eps in eps_list:
                p = paired.get((label(env, eps), mcp_method(env)))
                if not p or p["metrics"][metric]["n"] < 2:
                    continue
                s = p["metrics"][metric]
                good = s["ci_low"] > 0 if better == "higher" else s["ci_high"] < 0
                bad = s["ci_high"] < 0 if better == "higher" else s["ci_low"] > 0
                verdict = "MCP better" if good else "PEBBLE better" if bad else "no clear difference"
                lines.append(f"- {metric}, {env}, eps {eps:g}: {verdict} (MCP − PEBBLE {fmt(s['mean'], 4)}, "
                             f"95% CI {_ci(s)}, n = {s['n']})")
    lines.append("")
    figures = []
    for metric in ("spearman_episode", "accuracy_oracle", "ece"):
        names = [f"{env} eps {eps:g}" for env in envs for eps in eps_list]
        mean, low, high = (np.full((len(names), 2), np.nan) for _ in range(3))
        for i, (env, eps) in enumerate((env, eps) for env in envs for eps in eps_list):
            for j, m in enumerate(("none", mcp_method(env))):
                g = groups.get((label(env, eps), m))
                if g and g["metrics"][metric]["n"]:
                    s = g["metrics"][metric]
                    mean[i, j], low[i, j], high[i, j] = s["mean"], s["mean"] - s["std"], s["mean"] + s["std"]
        path = grouped_bars(names, ["PEBBLE", "MCP"], mean, low, high, metric, fig_dir / f"robustness_{metric}.png",
                            title=f"{metric} over seeds (mean ± std)", force=True)
        figures.append((metric, path))
    for metric in ("spearman_episode", "accuracy_oracle", "ece"):
        names = [f"{env} eps {eps:g}" for env in envs for eps in eps_list]
        mean, low, high = (np.full((len(names), 1), np.nan) for _ in range(3))
        for i, (env, eps) in enumerate((env, eps) for env in envs for eps in eps_list):
            p = paired.get((label(env, eps), mcp_method(env)))
            if p and p["metrics"][metric]["n"]:
                s = p["metrics"][metric]
                mean[i, 0], low[i, 0], high[i, 0] = s["mean"], s["ci_low"], s["ci_high"]
        path = grouped_bars(names, ["MCP − PEBBLE"], mean, low, high, f"Δ {metric}",
                            fig_dir / f"robustness_paired_{metric}.png",
                            title=f"paired difference MCP − PEBBLE in {metric} (mean, 95% bootstrap CI)", force=True)
        figures.append((f"paired {metric}", path))
    example_env = "cheetah" if "cheetah" in envs else envs[0]
    example = {r["grid_method"]: r for r in results
               if r["grid_env"] == example_env and r["eps"] == 0.1 and r["grid_seed"] == 0}
    for method, r in sorted(example.items()):
        path = reliability_diagram(r["reliability"], r["ece"], fig_dir / f"reliability_{example_env}_eps0.1_{method}.png",
                                   title=f"{example_env}, eps 0.1, seed 0: {method.upper()}", force=True)
        figures.append((f"reliability, {example_env}, eps 0.1, seed 0, {method}", path))
    lines += ["## Figures", ""]
    lines += [f"![{name}]({rel}/{Path(p).name})" for name, p in figures]
    lines += ["", "## Commands and wall time", "", "```"]
    lines += [s["command"] for s in sessions] or [shlex.join(["python"] + argv)]
    lines += ["```", ""]
    total_cell = sum(r.get("train_seconds", 0) + r.get("eval_seconds", 0) for r in results)
    wall = sum(s.get("wall_seconds", 0) for s in sessions)
    lines += [f"- Sum over cells of training + evaluation time: {total_cell / 60:.1f} min "
              f"(mean {total_cell / max(len(results), 1):.1f} s per cell).",
              f"- Wall time of the grid invocations: {wall / 60:.1f} min in {len(sessions)} invocation(s), "
              f"workers {sorted({s.get('workers') for s in sessions})}.",
              f"- Machine: {platform.machine()}, {os.cpu_count()} logical CPUs shared with other work, "
              f"Python {platform.python_version()}."]
    notes = Path(cfg.out) / "notes.md"  # hand-written reading of the numbers, kept beside the results
    if notes.exists():
        lines += ["", notes.read_text().strip()]
    report.parent.mkdir(parents=True, exist_ok=True)
    tmp = report.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(report)


# ------------------------------------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    defaults = GridConfig()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default=",".join(defaults.envs), help="comma-separated envs (default: %(default)s)")
    p.add_argument("--eps", default=",".join(f"{e:g}" for e in defaults.eps), help="mistake probabilities")
    p.add_argument("--seeds", type=int, default=defaults.seeds, help="number of seeds (default: %(default)s)")
    p.add_argument("--n-pairs", type=int, default=defaults.n_pairs, help="pairs per dataset (default: %(default)s)")
    p.add_argument("--pool-episodes", type=int, default=defaults.pool_episodes)
    p.add_argument("--heldout", type=int, default=defaults.heldout)
    p.add_argument("--hidden", type=int, default=defaults.hidden)
    p.add_argument("--layers", type=int, default=defaults.layers)
    p.add_argument("--epochs", type=int, default=defaults.epochs)
    p.add_argument("--eval-pairs", type=int, default=defaults.eval_pairs)
    p.add_argument("--out", default=defaults.out, help="datasets, runs and results.jsonl (default: %(default)s)")
    p.add_argument("--workers", type=int, default=1, help="single-thread worker processes (default: %(default)s)")
    p.add_argument("--report", default=None, help="write the markdown report here after the grid (e.g. docs/results.md)")
    p.add_argument("--figures", default="docs/figures", help="folder of the report's PNGs (default: %(default)s)")
    p.add_argument("--report-only", action="store_true", help="only write the report from the results file")
    args = p.parse_args(argv)
    cfg = GridConfig(envs=tuple(args.envs.split(",")), eps=tuple(float(e) for e in args.eps.split(",")),
                     seeds=args.seeds, n_pairs=args.n_pairs, pool_episodes=args.pool_episodes, heldout=args.heldout,
                     hidden=args.hidden, layers=args.layers, epochs=args.epochs, eval_pairs=args.eval_pairs,
                     out=args.out)
    sessions_file = Path(cfg.out) / "sessions.jsonl"
    grid_file = Path(cfg.out) / "grid.json"
    if grid_file.exists() and args.report_only:
        old = json.loads(grid_file.read_text())
        cfg = GridConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in old.items()})
    elif grid_file.exists():
        # More envs or seeds extend a grid; any other change would mix budgets in one results file.
        old = json.loads(grid_file.read_text())
        new = json.loads(json.dumps(asdict(cfg)))
        changed = [k for k in new if k not in ("envs", "seeds") and old.get(k) != new[k]]
        if changed:
            print(f"error: {grid_file} holds a grid with other {', '.join(changed)}; use another --out",
                  file=sys.stderr)
            return 2
        cfg = GridConfig(**{**new, "envs": tuple(dict.fromkeys([*old["envs"], *cfg.envs])),
                            "seeds": max(old["seeds"], cfg.seeds), "eps": tuple(new["eps"]),
                            "methods": tuple(new["methods"])})

    def log(msg: str) -> None:
        print(f"{time.strftime('%H:%M:%S')} {msg}", flush=True)

    if not args.report_only:
        # A plain kill ends the grid through the finally below, so its wall time is still recorded.
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
        Path(cfg.out).mkdir(parents=True, exist_ok=True)
        grid_file.write_text(json.dumps(asdict(cfg), indent=2) + "\n")
        t0 = time.perf_counter()
        try:
            run_grid(cfg, args.workers, log)
        finally:
            append_line(sessions_file, {"command": shlex.join(["python", "benchmarks/robustness.py"] + argv),
                                        "workers": args.workers, "wall_seconds": time.perf_counter() - t0,
                                        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        log(f"grid done in {(time.perf_counter() - t0) / 60:.1f} min")
    if args.report or args.report_only:
        report = Path(args.report or "docs/results.md")
        sessions = load_results(sessions_file) if sessions_file.exists() else []
        write_report(cfg, report, Path(args.figures), sessions, argv)
        log(f"wrote {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
