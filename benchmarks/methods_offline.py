"""Offline comparison of reward learners under the mistake teacher: PEBBLE, MCP, SURF, MCP + SURF.

For every env and seed one dataset is generated with the mistake teacher (eps 0.1) and segments
stored at SURF's pre-crop length (60 steps DMControl, 35 Meta-world, 40 synthetic), so that all four
methods train on the same labelled pairs: PEBBLE and MCP on the full stored segments, SURF and
MCP + SURF on crops of them plus pseudo-labelled unlabelled pairs from the same pool. Every run of a
(env, seed) shares the dataset, training seed, validation split, initial weights, batch order and
the fixed iteration schedule (ceil(epochs * n_train / batch), as ``benchmarks/robustness.py``), and
is judged by ``eval.evaluate`` on the dataset's held-out episodes, with the seeds (0..4) and metrics
of the robustness benchmark.

Resumable: datasets on disk are reused, finished cells (one JSON line each in the results file) are
skipped, an interrupted training resumes from its last checkpoint. ``--report`` writes
docs/results-methods.md from the results file.

    python benchmarks/methods_offline.py --envs synthetic --seeds 1 --out /tmp/pilot          # pilot
    nice -n 10 python benchmarks/methods_offline.py --report docs/results-methods.md           # the grid
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # single thread, set before numpy/torch load
os.environ.setdefault("MKL_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from eval.results_log import append_line, finished_cells, fmt, load_results  # noqa: E402

METHODS = ("pebble", "mcp", "surf", "mcp+surf")
"""'pebble': --mixup none; 'mcp': --mixup beta=B; 'surf': --method surf; 'mcp+surf': both."""
BETA = {"dmc": 8.0, "synthetic": 8.0, "metaworld": 0.5}
"""MCP's beta per domain (paper appendix D.3)."""
STORED_LENGTH = {"dmc": 60, "metaworld": 35, "synthetic": 40}
"""Stored segment length per domain: SURF's length before cropping (Table 3); synthetic episodes
are short, so 40 (crops of 25-35)."""
REPORT_METRICS = ("spearman_episode", "accuracy_oracle", "ece", "nll", "spearman_step", "accuracy_labels")


@dataclass
class GridConfig:
    """The experiment grid and its CPU-sized budget."""

    envs: tuple[str, ...] = ("walker", "door-open")
    """Environments (``prefdata generate --env`` names)."""
    seeds: int = 5
    """Seeds 0..seeds-1 (as benchmarks/robustness.py); each seed has its own dataset and training seed."""
    methods: tuple[str, ...] = METHODS
    """Methods to compare (see METHODS)."""
    teacher: str = "mistake"
    """B-Pref teacher of every dataset (mistake: eps 0.1)."""
    n_pairs: int = 200
    """Labelled pairs per dataset (uniform queries)."""
    pool_episodes: int = 20
    """Episodes the segment pool (and SURF's unlabelled pairs) is cut from."""
    heldout: int = 100
    """Held-out episodes for evaluation (the paper's Figure 4 uses 100)."""
    hidden: int = 64
    """Reward MLP width (paper 256; CPU budget, as benchmarks/robustness.py)."""
    epochs: int = 50
    """Every method runs ceil(epochs * n_train / batch) iterations, no early stop."""
    batch: int = 128
    """Labelled pairs per member per step (paper 128); SURF adds mu = 4 times as many unlabelled."""
    eval_pairs: int = 2000
    """Fresh pairs from the held-out episodes for accuracy and calibration."""
    out: str = "benchmarks/methods_offline"
    """Folder for datasets, runs and the results file."""

    @property
    def results(self) -> Path:
        return Path(self.out) / "results.jsonl"


def domain_of(env: str) -> str:
    from prefdata.sources import resolve

    return resolve(env).domain


def dataset_path(cfg: GridConfig, env: str, seed: int) -> Path:
    return Path(cfg.out) / "datasets" / f"{env}-seed{seed}-{cfg.teacher}.h5"


def cell_key(env: str, seed: int, method: str) -> str:
    return f"{env}/seed={seed}/{method}"


def make_dataset(cfg: GridConfig, env: str, seed: int) -> float:
    """Generate the (env, seed) dataset unless it exists. Returns the seconds it took."""
    from prefdata.generate import GenerateConfig, generate
    from prefdata.sources import resolve
    from prefdata.teachers import Annotator, parse_teacher

    path = dataset_path(cfg, env, seed)
    if path.exists():
        return 0.0
    t0 = time.perf_counter()
    source = resolve(env)
    params = parse_teacher(cfg.teacher)
    config = GenerateConfig(n_pairs=cfg.n_pairs, annotators=[Annotator(params.name, params)],
                            segment_length=STORED_LENGTH[source.domain], n_pool_episodes=cfg.pool_episodes,
                            n_heldout=cfg.heldout, seed=seed,
                            command=f"benchmarks/methods_offline.py (generate {env} seed {seed})")
    generate(source, config, path)
    return time.perf_counter() - t0


def train_and_evaluate(cfg: GridConfig, env: str, seed: int, method: str) -> dict[str, Any]:
    """Train one reward model (resuming a killed run) and evaluate it on its dataset's held-out part."""
    import torch

    from eval.evaluation import EvalConfig, evaluate
    from reward_learning import TrainConfig, train

    torch.set_num_threads(1)
    data = dataset_path(cfg, env, seed)
    mixup = f"beta={BETA[domain_of(env)]:g}" if method.startswith("mcp") else "none"
    config = TrainConfig(hidden=cfg.hidden, batch=cfg.batch, epochs=cfg.epochs, schedule="mcp", mixup=mixup,
                         method="surf" if method.endswith("surf") else "pebble", seed=seed, threads=1,
                         command=f"benchmarks/methods_offline.py ({cell_key(env, seed, method)})")
    run_dir = Path(cfg.out) / "runs" / f"{env}-seed{seed}-{method}"
    t0 = time.perf_counter()
    train(data, config, run_dir, resume=run_dir.exists())
    t_train = time.perf_counter() - t0
    result = evaluate(run_dir, data, EvalConfig(n_pairs=cfg.eval_pairs))
    last = json.loads((run_dir / "metrics.jsonl").read_text().splitlines()[-1])
    result.update({"cell": cell_key(env, seed, method), "grid_env": env, "grid_seed": seed,
                   "method": method, "pseudo_label_rate": last.get("pseudo_label_rate"),
                   "train_seconds": t_train, "eval_seconds": time.perf_counter() - t0 - t_train})
    return result


def run_grid(cfg: GridConfig, log) -> None:
    """Seed-major order, so that an interrupted grid holds complete seeds for every method."""
    done = finished_cells(cfg.results)
    cells = [(env, seed, m) for seed in range(cfg.seeds) for env in cfg.envs for m in cfg.methods
             if cell_key(env, seed, m) not in done]
    log(f"{len(cells)} cells to run ({len(done)} already done)")
    t0 = time.perf_counter()
    for k, (env, seed, method) in enumerate(cells, 1):
        seconds = make_dataset(cfg, env, seed)
        if seconds:
            log(f"dataset {env} seed {seed} generated in {seconds:.1f}s")
        out = train_and_evaluate(cfg, env, seed, method)
        append_line(cfg.results, out)
        elapsed = time.perf_counter() - t0
        rate = out["pseudo_label_rate"]
        log(f"[{k}/{len(cells)}] {out['cell']}: spearman {out['spearman_episode']:.3f} "
            f"acc_oracle {out['accuracy_oracle']:.3f} ece {out['ece']:.3f}"
            + ("" if rate is None else f" pseudo-labelled {rate:.2f}")
            + f" (train {out['train_seconds']:.1f}s, eval {out['eval_seconds']:.1f}s; elapsed {elapsed / 60:.1f} min)")


# ------------------------------------------------------------------------------------------ report


def write_report(cfg: GridConfig, report: Path, sessions: list[dict]) -> None:
    from eval.compare import CompareConfig, compare_results

    results = load_results(cfg.results)
    comparison = compare_results(results, CompareConfig(metrics=REPORT_METRICS, baseline="pebble"))
    groups = {(g["dataset"], g["method"]): g for g in comparison["groups"]}
    paired = {(p["dataset"], p["method"]): p for p in comparison["paired"]}
    envs = [e for e in cfg.envs if any(r["grid_env"] == e for r in results)]
    label = {env: next(f"{r['env']}/{r['teacher']}" for r in results if r["grid_env"] == env) for env in envs}
    methods = [m for m in cfg.methods if any(r["method"] == m for r in results)]
    lines = ["# Offline comparison of reward learners: PEBBLE, MCP, SURF, MCP + SURF", "",
             f"Written by `benchmarks/methods_offline.py` from `{cfg.results}` ({len(results)} evaluated runs). "
             "Everything below is measured. The four methods of one (env, seed) share the dataset, training seed, "
             "validation split, initial weights, labelled batch order and iteration count; they differ only in "
             "the loss (mixup term, SURF's cropping and pseudo-labelled pairs).", "",
             "## Setup and CPU budget", "",
             f"- Datasets: envs {', '.join(envs)}; teacher `{cfg.teacher}` (B-Pref mistake, eps 0.1); per seed a pool "
             f"of {cfg.pool_episodes} episodes, {cfg.heldout} held-out episodes, {cfg.n_pairs} uniform queries; "
             "segments stored at SURF's pre-crop length (DMControl 60, Meta-world 35, synthetic 40 steps), so the "
             "teacher labels the whole stored segment and PEBBLE / MCP train on it.",
             f"- Reward models (CPU-sized, not the paper's): 3 MLPs with 3 hidden layers of {cfg.hidden} (paper 256), "
             f"batch {cfg.batch}, Adam 3e-4, validation fraction 0.1, ceil({cfg.epochs} * n_train / {cfg.batch}) "
             "iterations for every method, one CPU thread.",
             "- MCP: beta 8 (DMControl, synthetic) / 0.5 (Meta-world), loss on original plus mixed pairs.",
             "- SURF (paper Table 3): mu = 4 unlabelled pairs per labelled pair drawn uniformly from the pool each "
             "step, hard pseudo-labels where max(P, 1 - P) >= tau (0.99; 0.999 for cheetah, window-open, "
             "sweep-into), crops of stored length - 15 to - 5 steps (one length per pair, independent offsets), "
             "unlabelled loss weight 1. MCP + SURF mixes the labelled batch, then crops.",
             f"- Evaluation (`eval.evaluate`, as docs/results.md): Spearman of predicted vs true return over the "
             f"{cfg.heldout} held-out episodes; accuracy and calibration on {cfg.eval_pairs} fresh held-out pairs "
             "(oracle labels; ECE with 10 bins). Aggregates over seeds: mean, sample std, IQM, 95% bootstrap CI "
             "(eval.compare). Paired: method minus PEBBLE on the same dataset and seed.",
             "- Differences from the paper: offline uniform queries (no online disagreement sampling, no policy "
             "learning); smaller networks; SURF's unlabelled pairs come from the offline pool, not a replay buffer.",
             ""]
    for metric, title, better in (("spearman_episode", "Spearman of episode returns (held-out)", "higher"),
                                  ("accuracy_oracle", "Pair accuracy against oracle labels", "higher"),
                                  ("ece", "Expected calibration error against oracle labels", "lower"),
                                  ("nll", "NLL against oracle labels", "lower")):
        lines += [f"## {title} ({better} is better)", "",
                  "| env | method | n | mean ± std | IQM | 95% CI | − PEBBLE (paired) | 95% CI "
                  "| better than PEBBLE in |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for env in envs:
            for m in methods:
                g = groups.get((label[env], m))
                if g is None:
                    continue
                s = g["metrics"][metric]
                p = paired.get((label[env], m))
                diff = "– | – | –"
                if p is not None:
                    d = p["metrics"][metric]
                    v = np.asarray(d["values"])
                    wins = int(np.sum(v > 0 if better == "higher" else v < 0))
                    diff = f"{fmt(d['mean'], 4)} | [{fmt(d['ci_low'])}, {fmt(d['ci_high'])}] | {wins}/{len(v)}"
                lines.append(f"| {env} | {m} | {s['n']} | {fmt(s['mean'])} ± {fmt(s['std'])} | {fmt(s['iqm'])} | "
                             f"[{fmt(s['ci_low'])}, {fmt(s['ci_high'])}] | {diff} |")
        lines.append("")
    lines += ["## SURF's pseudo-labels and cost", "",
              "| env | method | pseudo-labelled share of unlabelled pairs (last epoch, mean) | train s (mean) |",
              "|---|---|---|---|"]
    for env in envs:
        for m in methods:
            rs = [r for r in results if r["grid_env"] == env and r["method"] == m]
            rates = [r["pseudo_label_rate"] for r in rs if r.get("pseudo_label_rate") is not None]
            lines.append(f"| {env} | {m} | {fmt(float(np.mean(rates)) if rates else None, 2)} | "
                         f"{fmt(float(np.mean([r['train_seconds'] for r in rs])), 1)} |")
    lines += ["", "## Findings (from the paired differences)", ""]
    for metric, better in (("spearman_episode", "higher"), ("accuracy_oracle", "higher"), ("ece", "lower")):
        for env in envs:
            for m in methods:
                p = paired.get((label[env], m))
                if not p or p["metrics"][metric]["n"] < 2:
                    continue
                s = p["metrics"][metric]
                good = s["ci_low"] > 0 if better == "higher" else s["ci_high"] < 0
                bad = s["ci_high"] < 0 if better == "higher" else s["ci_low"] > 0
                verdict = f"{m} better" if good else "PEBBLE better" if bad else "no clear difference"
                lines.append(f"- {metric}, {env}, {m}: {verdict} ({m} − PEBBLE {fmt(s['mean'], 4)}, 95% CI "
                             f"[{fmt(s['ci_low'])}, {fmt(s['ci_high'])}], n = {s['n']})")
    total = sum(r["train_seconds"] + r["eval_seconds"] for r in results)
    lines += ["", "## Commands and wall time", "", "```"]
    lines += [s["command"] for s in sessions] or ["python benchmarks/methods_offline.py"]
    lines += ["```", "",
              f"- Sum over cells of training + evaluation time: {total / 60:.1f} min "
              f"(mean {total / max(len(results), 1):.1f} s per cell); dataset generation not included.",
              f"- Wall time of the invocations: {sum(s.get('wall_seconds', 0) for s in sessions) / 60:.1f} min.",
              f"- Machine: {platform.machine()}, {os.cpu_count()} logical CPUs shared with other work, one thread, "
              f"Python {platform.python_version()}."]
    report.parent.mkdir(parents=True, exist_ok=True)
    tmp = report.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(report)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    d = GridConfig()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default=",".join(d.envs), help="comma-separated envs (default: %(default)s)")
    p.add_argument("--seeds", type=int, default=d.seeds, help="number of seeds (default: %(default)s)")
    p.add_argument("--methods", default=",".join(d.methods), help="comma-separated, of " + ", ".join(METHODS))
    p.add_argument("--n-pairs", type=int, default=d.n_pairs, help="pairs per dataset (default: %(default)s)")
    p.add_argument("--pool-episodes", type=int, default=d.pool_episodes)
    p.add_argument("--heldout", type=int, default=d.heldout)
    p.add_argument("--hidden", type=int, default=d.hidden)
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--eval-pairs", type=int, default=d.eval_pairs)
    p.add_argument("--out", default=d.out, help="datasets, runs and results.jsonl (default: %(default)s)")
    p.add_argument("--report", default=None, help="write the markdown report here (e.g. docs/results-methods.md)")
    p.add_argument("--report-only", action="store_true", help="only write the report from the results file")
    args = p.parse_args(argv)
    methods = tuple(args.methods.split(","))
    if any(m not in METHODS for m in methods):
        print(f"error: --methods must be among {', '.join(METHODS)}", file=sys.stderr)
        return 2
    cfg = GridConfig(envs=tuple(args.envs.split(",")), seeds=args.seeds, methods=methods, n_pairs=args.n_pairs,
                     pool_episodes=args.pool_episodes, heldout=args.heldout, hidden=args.hidden,
                     epochs=args.epochs, eval_pairs=args.eval_pairs, out=args.out)
    grid_file, sessions_file = Path(cfg.out) / "grid.json", Path(cfg.out) / "sessions.jsonl"
    run_envs = cfg.envs
    if grid_file.exists():
        old = json.loads(grid_file.read_text())
        new = json.loads(json.dumps(asdict(cfg)))
        if args.report_only:
            cfg = GridConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in old.items()})
        elif {k: v for k, v in old.items() if k != "envs"} != {k: v for k, v in new.items() if k != "envs"}:
            print(f"error: {grid_file} holds another grid ({old}); use another --out", file=sys.stderr)
            return 2
        else:  # envs may be run one at a time (as their datasets become possible); the grid keeps all
            cfg.envs = tuple(dict.fromkeys([*old["envs"], *cfg.envs]))

    def log(msg: str) -> None:
        print(f"{time.strftime('%H:%M:%S')} {msg}", flush=True)

    if not args.report_only:
        Path(cfg.out).mkdir(parents=True, exist_ok=True)
        grid_file.write_text(json.dumps(asdict(cfg), indent=2) + "\n")
        t0 = time.perf_counter()
        try:
            run_grid(replace(cfg, envs=run_envs), log)
        finally:
            nice = os.nice(0)
            command = shlex.join(["python", "benchmarks/methods_offline.py"] + argv)
            append_line(sessions_file, {"command": f"nice -n {nice} {command}" if nice else command, "nice": nice,
                                        "wall_seconds": time.perf_counter() - t0,
                                        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        log(f"grid done in {(time.perf_counter() - t0) / 60:.1f} min")
    if args.report or args.report_only:
        report = Path(args.report or "docs/results-methods.md")
        write_report(cfg, report, load_results(sessions_file) if sessions_file.exists() else [])
        log(f"wrote {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
