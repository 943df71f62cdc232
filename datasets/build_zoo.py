"""Copy chosen snapshots of finished train-policy runs into the embedded zoo and write its card.

    python datasets/build_zoo.py [ENV ...]     (default: every task with a run under runs/zoo/)
    python datasets/build_zoo.py --reevaluate ENV ...   (the shipped snapshots again, 10 episodes each)

Per task it keeps at least eight (``choose``): the untrained actor, the best snapshot by return, the
best by success rate (Meta-world), and snapshots whose evaluated returns lie closest to evenly spaced
targets from the first to the best, more while a gap between consecutive kept returns is wider than
15% of the best; copies them to prefdata/zoo/, records them in prefdata/zoo/index.json, draws the
learning curve (docs/figures/zoo/ENV.png) and rewrites datasets/zoo-card.md (steps, returns with std
over the evaluation episodes, success, the random baseline, the command, wall time and CPU from the
training log, and the spread of segment returns of a pool).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefdata.envs import env_names, env_spec  # noqa: E402
from prefdata.generate import sample_segments  # noqa: E402
from prefdata.rl.agent import SAC_PRESETS  # noqa: E402
from prefdata.rollouts import SimulatorSource, zoo_dir  # noqa: E402

RUNS = ROOT / "runs" / "zoo"
ZOO = zoo_dir()
CARD = ROOT / "datasets" / "zoo-card.md"
FIGURES = ROOT / "docs" / "figures" / "zoo"
# How a run's budget changed while it ran (the command shown is the final one; snapshot steps follow it).
NOTES = {
    "cheetah": "The expert run (fast agent, 256x256) was planned for 1M steps and stopped at 350k once its "
               "best snapshot (641 +- 14) passed the 600 target; its state is committed in "
               "datasets/zoo-runs/cheetah-expert for a later --resume --warm-start. Its snapshots every 25k "
               "steps left a 30% gap where the curve climbs fastest (253 at 150k, 476 at 175k); a replay to "
               "180k with a snapshot every 5k fills it.",
    "quadruped": "The shipped snapshots come from the expert run (fast agent, 256x256, 2M steps planned, "
                 "datasets/zoo-runs/quadruped-expert): stopped at 160k steps and resumed exactly (--resume: the "
                 "checkpoint with its replay buffer), snapshot every 50k steps; stopped for good at 850k (939.9 +- "
                 "41.5), its targets met from 550k on. Before it: a 64x64 run (120k steps, best 270 +- 201 against "
                 "the random 204 +- 240) and a 128x128 run to 360k steps (best 629).",
}

# Notes for the Meta-world expert runs (`EXPERT=1 EXPERT_ONLY=metaworld bash datasets/zoo-train.sh`).
METAWORLD_EXPERT = ("An expert run: the fast agent at 2x256, batch 256, 300k steps, 10 evaluation episodes per snapshot. "
                    "The paper's 3x256 ran at about 42-45 steps a second here against about 90 for 2x256, so 2x256 is "
                    "the largest that fits the budget.")
EXPERT_NOTES = {
    "drawer-open": METAWORLD_EXPERT + " SAC learned to reach the handle and hold it (about 5 of the 10 reward a step, "
                   "the caging term) but not to pull: at 232.5k steps its handle stayed 0.19 m from the target, of "
                   "the drawer's 0.2 m travel, in each of 3 episodes checked, and no snapshot after 15k steps succeeded once.",
    "door-unlock": METAWORLD_EXPERT + " Its last 40k steps ran later, on another machine of the same "
                   "kind (a Xeon about half as fast: 15-30 steps a second against 70), continued with --resume "
                   "--warm-start from the 260k agent state: the replay buffer started empty, and success fell to 0.4 "
                   "over the next 10k steps before it came back to 0.8 at 277.5k-285k. The best snapshot (success "
                   "1.0 at 225k) is from before the warm start; the wall time counts both parts.",
    "sweep-into": METAWORLD_EXPERT + " It ran in two parts on a Xeon about half as fast as the one of the "
                  "other tasks (24-34 steps a second against 66-90): stopped at 160k steps and resumed exactly "
                  "(--resume: the checkpoint with its replay buffer); the wall time counts both parts. It "
                  "replaces the first zoo's 64x64 run (80k steps, best success 0.4).",
}


# Notes for the dense reruns (`DENSE=1 bash datasets/zoo-train.sh`), used where a task's run is one.
DENSE_NOTES = {
    "walker": "A rerun with the fast agent (256x256, batch 256) and a snapshot every 5k steps, so that consecutive "
              "kept returns are at most 15% of the best apart; it replaces the first zoo's 120k-step run "
              "(--sac small, 5 snapshots, best 956 +- 19 over 5 episodes, 960 +- 19 over 10).",
}


MIN_KEPT, MAX_GAP = 8, 0.15
"""At least this many snapshots per task, and consecutive kept returns at most this share of the
task's best apart (the zoo issue's coverage targets), where the run's snapshots allow it."""


def choose(snapshots: list[dict], key: str = "eval_return") -> list[dict]:
    """The untrained actor, the best snapshot, the most successful one (Meta-world), and snapshots
    from before the best whose returns lie closest to evenly spaced targets between the first and the
    best: ``MIN_KEPT`` of them at least, more while a gap between consecutive kept returns exceeds
    ``MAX_GAP`` of the best and some snapshot falls inside it."""
    first = snapshots[0]
    best = max(snapshots, key=lambda s: s[key])
    most_successful = max(snapshots, key=lambda s: (s["eval_success"], s[key]))
    chosen = {s["train_step"]: s for s in (first, best, most_successful)}
    lo, hi = first[key], best[key]
    earlier = [s for s in snapshots if s["train_step"] < best["train_step"]]
    for k in range(1, MIN_KEPT - 1):
        target = lo + k / (MIN_KEPT - 1) * (hi - lo)
        rest = [s for s in earlier if s["train_step"] not in chosen]
        if rest:
            pick = min(rest, key=lambda s: abs(s[key] - target))
            chosen[pick["train_step"]] = pick
    while True:  # fill the widest gap that some unchosen snapshot can split
        kept = sorted(chosen.values(), key=lambda s: s[key])
        gaps = [(b[key] - a[key], a, b) for a, b in zip(kept, kept[1:]) if b[key] - a[key] > MAX_GAP * abs(hi)]
        splitters = []
        for _, a, b in sorted(gaps, key=lambda g: -g[0]):
            inside = [s for s in earlier if s["train_step"] not in chosen and a[key] < s[key] < b[key]]
            if inside:
                mid = (a[key] + b[key]) / 2
                splitters.append(min(inside, key=lambda s: abs(s[key] - mid)))
                break
        if not splitters:
            break
        chosen[splitters[0]["train_step"]] = splitters[0]
    return sorted(chosen.values(), key=lambda s: s["train_step"])


def largest_gap(kept: list[dict], key: str = "eval_return") -> float:
    """The largest difference between consecutive kept returns, as a share of the best."""
    values = sorted(s[key] for s in kept)
    best = max(values)
    return max((b - a for a, b in zip(values, values[1:])), default=0.0) / best if best else 0.0


def reevaluate(env: str, path: Path, episodes: int = 10, seed: int = 0) -> dict:
    """A snapshot's deterministic return and success over ``episodes`` fixed-seed evaluation
    episodes (prefdata.rl.evaluation's seeds of ``seed``, disjoint from every pool seed)."""
    from prefdata.envs import make_env
    from prefdata.policy import load_snapshot
    from prefdata.rl.evaluation import deterministic, evaluate

    policy = load_snapshot(path)
    stats, _ = evaluate(make_env(env), deterministic(policy.name, policy.act), episodes, seed)
    return stats


def scripted_expert(env: str, episodes: int = 10, seed: int = 0) -> dict:
    """Meta-world's scripted policy (no noise) on the snapshots' evaluation episodes."""
    from prefdata.envs import make_env
    from prefdata.rl.evaluation import evaluate
    from prefdata.rollouts import expert_behaviour

    simulator = make_env(env)
    stats, _ = evaluate(simulator, expert_behaviour(simulator.spec, 0.0), episodes, seed)
    return stats


def plot_curve(env: str, snapshots: list[dict], kept: list[dict], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = [s["train_step"] for s in snapshots]
    ax.errorbar(steps, [s["eval_return"] for s in snapshots], yerr=[s.get("eval_return_std", 0) for s in snapshots],
                marker="o", markersize=3, capsize=2, label="evaluation return (mean +- std)")
    ax.scatter([s["train_step"] for s in kept], [s["eval_return"] for s in kept], s=60, facecolors="none",
               edgecolors="C3", label="kept in the zoo")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(f"{env}: SAC on the true reward")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def segment_spread(env: str, n_episodes: int, seed: int = 0) -> dict:
    source = SimulatorSource(env)
    pool = source.episodes(n_episodes, seed)
    H = source.default_segment_length
    e, s = sample_segments(pool, 2000, H, np.random.default_rng(seed))
    returns = pool.reward[pool.segment_steps(e, s, H)].sum(axis=1)
    q = np.quantile(returns, [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0])
    per_behaviour = {}
    for b, r in zip(pool.source_policy, pool.returns()):
        per_behaviour.setdefault(b, []).append(float(r))
    return {"H": H, "episodes": n_episodes, "quantiles": [round(float(x), 1) for x in q],
            "episode_return_by_behaviour": {b: round(float(np.mean(r)), 1) for b, r in per_behaviour.items()},
            "success_rate": None if pool.success is None else float(np.mean(
                [pool.success[a:b].any() for a, b in zip(pool.offsets[:-1], pool.offsets[1:])]))}


def log_summary(run: Path) -> list[str]:
    lines = (run / "train.log").read_text().splitlines()
    keep = [ln for ln in lines if " start " in ln or "snapshot" in ln or "resumed" in ln or "warm start" in ln]
    checkpoints = [ln for ln in lines if "checkpoint" in ln]
    return keep + checkpoints[-1:]


def task_run(env: str) -> Path:
    """The run a task's snapshots come from: its dense rerun once finished, else its expert run (which
    may still be training: its snapshots so far), else the first zoo's."""
    dense, expert = RUNS / f"{env}-dense", RUNS / f"{env}-expert"
    if (dense / "snapshots.json").exists() and (dense / "summary.json").exists() and not (dense / "INCOMPLETE").exists():
        return dense
    return expert if (expert / "snapshots.json").exists() else RUNS / env


# Settings a replay may differ in from its run: none of them changes the training path.
REPLAY_MAY_DIFFER = {"steps", "n_snapshots", "checkpoint_every", "out", "pause_after"}


def task_snapshots(env: str) -> tuple[Path, list[dict], list[str]]:
    """The task's run, its snapshots (each with ``source``, the file's path) and notes on replays.

    A replay (``runs/zoo/ENV-fine*``) is the same run trained again to an earlier step with more
    snapshots: the same seed and settings give the same weights, so its snapshots fill the run's
    curve between two of its own. The replay is refused unless its settings equal the run's (but
    for steps, snapshot count, checkpoint interval and folder) and it shares at least one trained
    step (after step 0) with the run, every shared step with the same evaluation returns."""
    run = task_run(env)
    by_step = {s["train_step"]: {**s, "source": run / s["file"]}
               for s in json.loads((run / "snapshots.json").read_text())}
    config = json.loads((run / "config.json").read_text())
    notes = []
    for replay in sorted(RUNS.glob(f"{env}-fine*")):
        if not (replay / "snapshots.json").exists():
            continue
        theirs = json.loads((replay / "config.json").read_text())
        differ = sorted(k for k in set(config) | set(theirs) if k not in REPLAY_MAY_DIFFER and config.get(k) != theirs.get(k))
        if differ:
            raise SystemExit(f"{replay} is not a replay of {run}: {', '.join(differ)} differ")
        rows = json.loads((replay / "snapshots.json").read_text())
        added, shared = [], 0
        for s in rows:
            step = s["train_step"]
            if step in by_step:
                own = by_step[step]
                if (own["eval_return"], own["eval_return_std"]) != (s["eval_return"], s["eval_return_std"]):
                    raise SystemExit(f"{replay} is not a replay of {run}: their snapshots at step {step} evaluate "
                                     f"to {s['eval_return']} and {own['eval_return']}")
                shared += step > 0
            else:
                by_step[step] = {**s, "source": replay / s["file"]}
                added.append(step)
        if not shared:
            raise SystemExit(f"{replay} shares no trained step with {run}, so nothing shows it is a replay of it")
        if added:
            steps = sorted(s["train_step"] for s in rows)
            every = int(min(np.diff(steps)))
            notes.append(f"Snapshots at {len(added)} more steps ({min(added)} to {max(added)}) come from a replay of this "
                         f"run (runs/zoo/{replay.name}: the same seed and settings to step {steps[-1]}, a snapshot "
                         f"every {every} steps), whose {shared} snapshots at trained steps this run also evaluated "
                         "gave the same returns to the last digit.")
    return run, [by_step[k] for k in sorted(by_step)], notes


def main(envs: list[str]) -> None:
    ZOO.mkdir(parents=True, exist_ok=True)
    index_path = ZOO / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    info_path = ROOT / "datasets" / "zoo-card.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    for env in envs:
        run, snapshots, replays = task_snapshots(env)
        chosen = choose(snapshots)
        for old in ZOO.glob(f"{env}-step*.safetensors"):
            old.unlink()
        for s in chosen:
            shutil.copy(s["source"], ZOO / Path(s["file"]).name)
        index[env] = [{"file": Path(s["file"]).name, "train_step": s["train_step"],
                       "eval_return": s["eval_return"], "eval_success": s["eval_success"]} for s in chosen]
        index_path.write_text(json.dumps({k: index[k] for k in env_names() if k in index}, indent=1) + "\n")
        config = json.loads((run / "config.json").read_text())
        info[env] = {"config": config, "random": json.loads((run / "random_baseline.json").read_text()),
                     "all_snapshots": [{k: s[k] for k in ("train_step", "eval_return", "eval_return_std",
                                                           "eval_success")} for s in snapshots],
                     "log": log_summary(run), "replays": replays, "finished": not (run / "INCOMPLETE").exists(),
                     "spread": segment_spread(env, 2 * (len(chosen) + 3))}
        if env_spec(env).domain == "metaworld":
            info[env]["scripted_expert"] = scripted_expert(env, config["eval_episodes"], config["seed"])
        info_path.write_text(json.dumps({k: info[k] for k in env_names() if k in info}, indent=1) + "\n")
        info[env]["largest_gap"] = largest_gap(chosen)
        plot_curve(env, snapshots, chosen, FIGURES / f"{env}.png")
        info_path.write_text(json.dumps({k: info[k] for k in env_names() if k in info}, indent=1) + "\n")
        print(f"{env}: kept steps {[s['train_step'] for s in chosen]}; largest gap {info[env]['largest_gap']:.2f} of the best")
    write_card({k: info[k] for k in env_names() if k in info}, index)


def run_note(env: str, out: str) -> str | None:
    """How the task's run came about, by the kind of run its snapshots come from."""
    if out.endswith("-dense"):
        return DENSE_NOTES.get(env)
    if out.endswith("-expert") and env_spec(env).domain == "metaworld":
        return EXPERT_NOTES.get(env, METAWORLD_EXPERT)
    return NOTES.get(env)


def preset_options(config: dict) -> str:
    """``--sac PRESET`` (the preset whose sizes the run used) and any --hidden / --batch-size on top."""
    sac = config["sac"]
    name = next((n for n, p in SAC_PRESETS.items() if list(p.hidden) == list(sac["hidden"])
                 and p.batch_size == sac["batch_size"] and p.actor_lr == sac["actor_lr"]), "small")
    preset = SAC_PRESETS[name]
    out = f"--sac {name}"
    if tuple(sac["hidden"]) != preset.hidden:
        out += " --hidden " + ",".join(map(str, sac["hidden"]))
    if sac["batch_size"] != preset.batch_size:
        out += f" --batch-size {sac['batch_size']}"
    return out


def training_facts(log: list[str], finished: bool = False) -> str:
    """Wall time and CPU as train-policy logged them (logs that record them), else an empty string."""
    import re

    cpu = next((m.group(1) for ln in log for m in [re.search(r" on (.+)$", ln)] if m and ("start" in ln or "resumed" in ln
                                                                                        or "warm start" in ln)), None)
    wall = [float(m.group(1)) for ln in log for m in [re.search(r"wall (\d+) s in all", ln)] if m]
    parts = []
    if wall:
        parts.append(f"{wall[-1] / 3600:.2f} h of training wall time" + ("" if finished else " so far"))
    if cpu:
        parts.append(f"on {cpu}")
    return (", ".join(parts) + ".") if parts else ""


def write_card(info: dict, index: dict) -> None:
    out = ["# Policy zoo card", "",
           "Actor snapshots shipped in `prefdata/zoo/` (float32 safetensors, actor weights only). Each task was",
           "trained by `prefdata train-policy` on the task's true reward, on one CPU thread, with the command",
           "shown (the whole zoo: `bash datasets/zoo-train.sh`, then `python datasets/build_zoo.py`).",
           "Returns are the mean (and std) over each task's deterministic evaluation episodes (fixed",
           "evaluation seeds; 5 for the first zoo, 10 for the expert runs); the random baseline is a",
           "uniform-random policy on the same episodes. Each task keeps at least 8 snapshots where its",
           "run has them, with no gap between consecutive kept returns over 15% of the best where a",
           "snapshot can fill it; the largest gap left is stated.",
           "`generate` pools mix these snapshots (action noise 0.1), a uniform-random policy and, on",
           "Meta-world, the scripted expert with noise 0.1 and 0.5.", ""]
    for env, d in info.items():
        c = d["config"]
        spec = env_spec(env)
        out += [f"## {env} ({spec.env_id})", "",
                f"Command: `prefdata train-policy --env {env} --steps {c['steps']} {preset_options(c)} --seed {c['seed']} "
                f"--snapshots {c['n_snapshots']} --eval-episodes {c['eval_episodes']} "
                f"--checkpoint-every {c['checkpoint_every']} --out {c['out']}`",
                f"(SAC {'x'.join(map(str, c['sac']['hidden']))}, batch {c['sac']['batch_size']}, "
                f"lr {c['sac']['actor_lr']:g}, {c['random_steps']} random steps first).",
                *([note] if (note := run_note(env, c["out"])) else []),
                *d.get("replays", []),
                *([facts] if (facts := training_facts(d["log"], d.get("finished", False))) else []),
                *([f"Largest gap between consecutive kept returns: {100 * d['largest_gap']:.1f}% of the best."]
                  if "largest_gap" in d else []),
                *([f"![{env} learning curve](../docs/figures/zoo/{env}.png)"] if (FIGURES / f"{env}.png").exists() else []),
                "",
                f"Random policy: return {d['random']['return_mean']:.1f} +- {d['random']['return_std']:.1f}, "
                f"success {d['random']['success_rate']:.2f}.", "",
                "| step | eval return | std | success | in zoo |", "|---:|---:|---:|---:|:-:|"]
        kept = {s["train_step"] for s in index.get(env, [])}
        for s in d["all_snapshots"]:
            out.append(f"| {s['train_step']} | {s['eval_return']:.1f} | {s['eval_return_std']:.1f} | "
                       f"{s['eval_success']:.2f} | {'yes' if s['train_step'] in kept else ''} |")
        if "scripted_expert" in d:
            top = max(d["all_snapshots"], key=lambda s: (s["eval_success"], s["eval_return"]))
            ex = d["scripted_expert"]
            supplies = ex["success_rate"] > top["eval_success"] or (
                ex["success_rate"] == top["eval_success"] and ex["return_mean"] > top["eval_return"])
            out += ["", f"Best SAC success: {top['eval_success']:.2f} (step {top['train_step']}, return "
                    f"{top['eval_return']:.1f}). Meta-world's scripted expert on the same {ex['episodes']} episodes: "
                    f"success {ex['success_rate']:.2f}, return {ex['return_mean']:.1f} +- {ex['return_std']:.1f}; "
                    + ("it still supplies the top of the pools' range." if supplies else
                       "SAC's best snapshot reaches it, so the top of the range no longer depends on it.")]
        if d.get("reevaluated"):
            out += ["", f"The shipped snapshots evaluated again over {d['reevaluated'][0]['episodes']} deterministic "
                    "episodes (the expert runs' count; `python datasets/build_zoo.py --reevaluate "
                    f"{env}`, on {d['reevaluated'][0]['cpu']}):", "",
                    "| step | return | std | success |", "|---:|---:|---:|---:|"]
            out += [f"| {r['train_step']} | {r['return_mean']:.1f} | {r['return_std']:.1f} | {r['success_rate']:.2f} |"
                    for r in d["reevaluated"]]
        sp = d["spread"]
        out += ["", f"Segment returns (H = {sp['H']}) of a default-mix pool of {sp['episodes']} episodes, "
                f"quantiles 0/10/25/50/75/90/100 %: {sp['quantiles']}.",
                "Mean episode return per behaviour: " + ", ".join(
                    f"{b} {r}" for b, r in sp["episode_return_by_behaviour"].items()) + "."]
        if sp["success_rate"] is not None:
            out.append(f"Episodes of that pool with a success: {sp['success_rate']:.2f}.")
        out += ["", "Training log (summary):", "", "```", *d["log"], "```", ""]
    CARD.write_text("\n".join(out))


def reevaluate_shipped(envs: list[str], episodes: int = 10) -> None:
    """Evaluate each task's shipped snapshots again over ``episodes`` episodes and rewrite the card."""
    from prefdata.common.machine import cpu_name

    index = json.loads((ZOO / "index.json").read_text())
    info_path = ROOT / "datasets" / "zoo-card.json"
    info = json.loads(info_path.read_text())
    for env in envs:
        rows = []
        for s in index[env]:
            stats = reevaluate(env, ZOO / s["file"], episodes)
            rows.append({"train_step": s["train_step"], "episodes": episodes, "cpu": cpu_name(),
                         **{k: float(stats[k]) for k in ("return_mean", "return_std", "success_rate")}})
            print(f"{env} step {s['train_step']}: {stats['return_mean']:.1f} +- {stats['return_std']:.1f}")
        info[env]["reevaluated"] = rows
    info_path.write_text(json.dumps({k: info[k] for k in env_names() if k in info}, indent=1) + "\n")
    write_card({k: info[k] for k in env_names() if k in info}, index)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--reevaluate"]:
        reevaluate_shipped(sys.argv[2:])
    else:
        main(sys.argv[1:] or [e for e in env_names() if (task_run(e) / "snapshots.json").exists()])
