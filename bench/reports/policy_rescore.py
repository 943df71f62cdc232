"""Finished policy runs' final policies scored again on more evaluation episodes: how much of a
policy score's seed-to-seed spread is the evaluation's own noise.

    python -m bench.reports.policy_rescore RUN [RUN ...] --episodes N [--out FILE.json]
    python -m bench.reports.policy_rescore --sweep SWEEP --episodes N [--out FILE.json]
    python -m bench.reports.policy_rescore --sweep SWEEP --episodes N --update --out FILE.json

``RUN``: a finished ``reward-eval policy`` run folder, or a sweep cell folder holding one
(``work/policy``); ``--sweep``: every cell its results log records as done, in the log's order (a
policy grid's sweep folder: ``results.jsonl`` and ``cells/``). Each run's final policy (``policy.safetensors``, deterministic) is run on the
first ``N`` episodes of the run's own evaluation stream (``prefdata.rl.evaluation.episode_seed``),
so its first ``eval_episodes`` are the episodes the run's last evaluation used: the script checks
that it gives the curve's final score again (exactly, same machine; a mismatch is reported), then
scores the policy on all ``N`` with the run's own references (random and best returns). Across
runs it prints the mean and seed-to-seed standard deviation of each score.

``--update`` is for a grid that runs across machines, whose cell folders stay on the machine that
ran them while its log is committed: the rows already in ``--out`` are kept, the finished cells
whose runs are here and that have no row yet are rescored and added, and the finished cells that
have neither (a cell ``reward-sweep adopt`` marked done has its record here, not its run) are
listed as not rescored (``missing`` in the file). Run it before a machine goes, so
each cell is rescored where it ran.

The policies are the runs' last ones, so this reads the final evaluation (``final_score``), not
``policy_score_last3`` (the mean of the last three evaluations, whose earlier two policies are not
kept).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError


def finished_cells(sweep: Path, present_only: bool = False) -> list[tuple[dict, Path | None]]:
    """A sweep's finished cells (log records) in the log's order, each with its folder, found by the
    key that ends its name; a cell without its folder is refused, or with ``present_only`` given
    None (its folder was on another machine)."""
    from eval.results_log import done_records

    log, cells = sweep / "results.jsonl", sweep / "cells"
    if not log.is_file() or not (cells.is_dir() or present_only):
        raise PrefDataError(f"--sweep {sweep}: no results.jsonl and cells/ there")
    out: list[tuple[dict, Path | None]] = []
    for _, r in done_records([log]):
        found = sorted(cells.glob(f"*-{cell_key(r)}")) if cells.is_dir() else []
        if len(found) > 1 or (len(found) == 0 and not present_only):
            raise PrefDataError(f"--sweep {sweep}: {len(found)} cell folders for the finished cell {r.get('label')}")
        out.append((r, found[0] if found else None))
    if not out:
        raise PrefDataError(f"--sweep {sweep}: its log records no finished cell")
    return out


def sweep_cells(sweep: Path) -> list[Path]:
    """The folders of a sweep's finished cells, found by the key that ends their names."""
    return [folder for _, folder in finished_cells(sweep) if folder is not None]


def cell_key(record: dict) -> str:
    """The 12 hex digits of a cell's key that end its folder's name."""
    return str(record["key"])[:12]


def row_key(row: dict) -> str | None:
    """The cell key a rescore row's run path ends with (its cell folder's name), or None."""
    found = [m.group(1) for part in Path(str(row.get("run", ""))).parts if (m := re.search(r"-([0-9a-f]{12})$", part))]
    return found[-1] if found else None


def read_rows(path: Path, episodes: int) -> list[dict]:
    """The rows of an earlier ``--out`` file, each a cell's, all on ``episodes`` episodes."""
    try:
        rows = json.loads(path.read_text())["rows"]
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise TypeError("rows is not a list of objects")
        counts = {int(r["episodes"]) for r in rows}
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise PrefDataError(f"--out {path} is not a rescore file ({type(e).__name__}: {e})") from None
    if counts - {episodes}:
        raise PrefDataError(f"--out {path} holds rows on {sorted(counts)} episodes, not --episodes {episodes}")
    for r in rows:
        if row_key(r) is None:
            raise PrefDataError(f"--out {path}: the row of {r.get('run')} names no cell folder")
    return rows


def update(sweep: Path, out: Path, episodes: int) -> tuple[list[dict], list[tuple[dict, dict]], list[str], list[str]]:
    """For ``--update``: the rows of ``out`` kept (in the log's order), the runs still to rescore
    (checked, each with its log record), the labels of the finished cells neither holds (no folder
    here, or one without its run: ``reward-sweep adopt`` writes a cell's record alone) and every
    finished cell's key in the log's order."""
    cells = finished_cells(sweep, present_only=True)
    old = {row_key(r): r for r in read_rows(out, episodes)} if out.exists() else {}
    known = {cell_key(r) for r, _ in cells}
    stale = [r["run"] for k, r in old.items() if k not in known]
    if stale:
        raise PrefDataError(f"--out {out}: {stale[0]} is no finished cell of --sweep {sweep}")
    kept, todo, missing = [], [], []
    for record, folder in cells:
        if cell_key(record) in old:
            kept.append(old[cell_key(record)])
        elif folder is not None and any((f / "summary.json").exists() for f in (folder, folder / "work" / "policy")):
            todo.append((record, check_run(folder, episodes)))
        else:
            missing.append(str(record.get("label")))
    return kept, todo, missing, [cell_key(r) for r, _ in cells]


def run_folder(path: Path) -> Path:
    """The policy run inside ``path`` (the folder itself or a sweep cell's ``work/policy``)."""
    for candidate in (path, path / "work" / "policy"):
        if (candidate / "summary.json").is_file() and (candidate / "policy.safetensors").is_file():
            return candidate
    raise PrefDataError(f"{path} holds no finished reward-eval policy run (summary.json and policy.safetensors)")


def check_run(path: Path, episodes: int) -> dict:
    """Everything ``rescore`` reads from a run, checked before any episode runs: a missing or broken
    file, an unfinished run, too few episodes or a success-rate score are PrefDataErrors."""
    folder = run_folder(path)
    try:
        summary = json.loads((folder / "summary.json").read_text())
        config = json.loads((folder / "config.json").read_text())["config"]
        run = {"path": path, "folder": folder, "env": str(summary["env"]), "reward": summary["reward"], "done": summary.get("done"),
               "final_score": float(summary["final_score"]), "reference": dict(summary["reference"]),
               "first": int(config["eval_episodes"]), "seed": int(config["seed"])}
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise PrefDataError(f"{folder}: its summary.json or config.json cannot be read ({type(e).__name__}: {e})") from None
    if not run["done"]:
        raise PrefDataError(f"{folder} is not finished")
    if episodes < run["first"]:
        raise PrefDataError(f"--episodes {episodes} is fewer than {folder}'s own {run['first']}")
    if run["reference"].get("value") != "return_mean":
        raise PrefDataError(f"{folder}: rescoring reads returns, the run scored {run['reference'].get('value')}")
    return run


def rescore(run: dict, episodes: int) -> dict:
    """The final policy of a run ``check_run`` read, on ``episodes`` evaluation episodes; its scores on
    the run's first ``eval_episodes`` and on all of them."""
    from eval.policy import score
    from prefdata.envs import make_env
    from prefdata.policy import load_snapshot
    from prefdata.rl.evaluation import deterministic, evaluate

    env = make_env(run["env"])
    policy = load_snapshot(run["folder"] / "policy.safetensors")
    _, eps = evaluate(env, deterministic(policy.name, policy.act), episodes, run["seed"])
    returns = np.array([float(e.reward.sum(dtype=np.float64)) for e in eps])
    ref, first = run["reference"], run["first"]
    again = score(float(np.mean(returns[:first])), ref["random"], ref["best"])
    return {"run": str(run["path"]), "seed": run["seed"], "reward": run["reward"], "final_score": run["final_score"],
            "final_score_again": again, "same_as_the_curve": bool(again == run["final_score"]),
            "episodes": episodes, "score": score(float(np.mean(returns)), ref["random"], ref["best"]),
            "return_sd": float(np.std(returns)), "below_half_best": int(np.sum(returns < 0.5 * ref["best"]))}


def summarise(rows: list[dict]) -> dict:
    def spread(key):
        v = np.array([r[key] for r in rows], dtype=np.float64)
        return {"mean": float(v.mean()) if len(v) else math.nan, "sd": float(v.std(ddof=1)) if len(v) > 1 else math.nan}

    return {"runs": len(rows), "final_score": spread("final_score"), "score": spread("score"),
            "episodes": rows[0]["episodes"] if rows else 0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="*", type=Path, metavar="RUN")
    p.add_argument("--sweep", type=Path, default=None, help="every finished cell of this sweep folder, instead of RUNs")
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--out", type=Path, default=None, help="write the rows and the summary as JSON")
    p.add_argument("--update", action="store_true",
                   help="with --sweep and --out: keep --out's rows, add the finished cells here that it lacks")
    args = p.parse_args(argv)
    missing: list[str] = []
    try:
        if args.out is not None and args.out.is_dir():
            raise PrefDataError(f"--out {args.out} is a folder; give a file")
        if (args.sweep is None) == (not args.runs):
            raise PrefDataError("give RUN folders or --sweep SWEEP, one of the two")
        if args.update and (args.sweep is None or args.out is None):
            raise PrefDataError("--update needs --sweep and --out")
        if args.update:
            kept, todo, missing, order = update(args.sweep, args.out, args.episodes)
            fresh = {cell_key(record): rescore(run, args.episodes) for record, run in todo}
            by_key = {row_key(r): r for r in kept} | fresh
            rows = [by_key[k] for k in order if k in by_key]
            print(f"{len(kept)} rows kept from {args.out}, {len(fresh)} cells rescored here, "
                  f"{len(missing)} finished cells with neither (their folders are not on this machine)")
        else:
            folders = sweep_cells(args.sweep) if args.sweep is not None else args.runs
            runs = [check_run(r, args.episodes) for r in folders]  # every run checked before any episode runs
            rows = [rescore(run, args.episodes) for run in runs]
    except PrefDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    report: dict = {"rows": rows, "summary": summarise(rows)}
    if args.update:
        report["missing"] = missing
    for r in rows:
        print(f"seed {r['seed']:>3} {r['reward']:<8} final score {r['final_score']:6.1f} (again: {r['final_score_again']:6.1f}"
              f"{'' if r['same_as_the_curve'] else ', DIFFERS'}), on {r['episodes']} episodes {r['score']:6.1f}, "
              f"below half the best return {r['below_half_best']}/{r['episodes']}")
    s = report["summary"]
    print(f"{s['runs']} runs: final score {s['final_score']['mean']:.1f} sd {s['final_score']['sd']:.1f}; "
          f"on {s['episodes']} episodes {s['score']['mean']:.1f} sd {s['score']['sd']:.1f}")
    if args.out is not None:
        from prefdata.common.atomic import replace_text

        try:
            replace_text(args.out, json.dumps(report, indent=1) + "\n", "rescore")
        except PrefDataError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
