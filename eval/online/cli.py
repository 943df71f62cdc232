"""``pebble-finetune``: online PEBBLE (optionally MCP) fine-tuning of a policy on a learned reward.

Every FinetuneConfig field is an option (its docstring is its --help); ``--preset paper`` takes the
paper's settings for the env, ``--preset cpu`` (the default) the CPU-sized ones, and options given
explicitly override the preset.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import math
import sys
from dataclasses import fields
from typing import Sequence

from prefdata.common.cli import nonneg_int, positive_int, print_json, run_cli

from eval.online.feedback import QUERY_METHODS
from eval.online.finetune import METHODS, PRESETS, FinetuneConfig, finetune, preset


def field_docs(cls) -> dict[str, str]:
    """The docstring under each dataclass field, by name (one source of truth for --help)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    return {node.target.id: " ".join(str(nxt.value.value).split())
            for node, nxt in zip(body, body[1:])
            if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)}


def _widths(text: str) -> tuple[int, ...]:
    try:
        widths = tuple(int(w) for w in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated widths such as 256,256, got {text!r}") from None
    if not widths or min(widths) < 1:
        raise argparse.ArgumentTypeError(f"widths must be >= 1, got {text!r}")
    return widths


_TYPES = {"seed_steps": nonneg_int, "unsup_steps": nonneg_int, "reset_updates": nonneg_int, "seed": nonneg_int,
          "sac_hidden": _widths}
_CHOICES = {"baseline": ("none", "sac"), "query": QUERY_METHODS, "offline_labels": ("drop", "keep"),
            "reward_schedule": ("pebble", "mcp"), "method": METHODS}
_REQUIRED_FIRST = ("env", "reward", "teacher", "feedback", "steps", "mixup", "interval", "baseline")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pebble-finetune",
        description="Train SAC online on a learned reward (ensemble mean; the true reward is only measured), "
                    "with PEBBLE feedback sessions from a simulated B-Pref teacher, optionally MCP mixup in the "
                    "reward updates. Starts from a reward-train run (--reward) or from scratch with PEBBLE's "
                    "unsupervised pre-training. Writes DIR/curve.csv and curve.png, DIR/labels.h5 (the online "
                    "labels as a dataset), DIR/reward/ (the final reward run), DIR/checkpoint.pt, "
                    "DIR/summary.json. See docs/pebble.md.")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--preset", choices=PRESETS, default="cpu",
                   help="base settings: 'cpu' (sized for a CPU, the defaults shown) or 'paper' (the paper's: 1M "
                        "steps, Table 1 SAC, Table 2 feedback for the env); explicit options override it "
                        "(default: %(default)s)")
    p.add_argument("--resume", action="store_true",
                   help="continue a killed or paused run from its checkpoint, or extend a finished one to more --steps")
    p.add_argument("--force", action="store_true", help="replace an existing run folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    docs = field_docs(FinetuneConfig)
    defaults = FinetuneConfig()
    order = list(_REQUIRED_FIRST) + [f.name for f in fields(FinetuneConfig) if f.name not in _REQUIRED_FIRST]
    kinds = {f.name: f for f in fields(FinetuneConfig)}
    for name in order:
        if name == "command":
            continue
        flag = "--" + name.replace("_", "-")
        default = getattr(defaults, name)
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        help_text = f"{docs.get(name, '')} (cpu default: {shown})"
        if isinstance(default, bool):
            p.add_argument(flag, dest=name, action=argparse.BooleanOptionalAction, default=None, help=help_text)
            continue
        kind = _TYPES.get(name) or (positive_int if kinds[name].type in ("int", "int | None") else
                                    float if kinds[name].type == "float" else str)
        p.add_argument(flag, dest=name, type=kind, choices=_CHOICES.get(name), default=None, help=help_text)
    p.set_defaults(func=cmd_finetune)
    return p


def config_from_args(args: argparse.Namespace) -> FinetuneConfig:
    given = {f.name: getattr(args, f.name) for f in fields(FinetuneConfig)
             if f.name != "command" and getattr(args, f.name) is not None}
    env = given.get("env", FinetuneConfig.env)
    return FinetuneConfig(**{**preset(args.preset, env), **given, "command": getattr(args, "command_line", "")})


def cmd_finetune(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    summary = finetune(config, args.out, resume=args.resume, force=args.force, progress=args.progress)
    if args.json:
        print_json(summary)
        return 0
    if not summary["done"]:
        print(f"paused at step {summary['step']}; continue with the same command and --resume")
        return 0
    rand = summary["random_policy"]
    success = summary["final_eval_success"]
    print(f"{summary['env_id']}: {summary['steps']} steps, {summary['queries']} queries "
          f"({summary['labels']} answered) in {summary['wall_s']:.0f} s")
    print(f"final eval return {summary['final_eval_return']:.1f} (best {summary['best_eval_return']:.1f}; "
          f"random policy {rand['return']:.1f})" + ("" if math.isnan(success) else f", success {success:.2f}"))
    print(f"outputs in {args.out}: " + ", ".join(summary["outputs"].values()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
