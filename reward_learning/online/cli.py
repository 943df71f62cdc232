"""``pebble-finetune``: online PEBBLE (optionally MCP) fine-tuning of a policy on a learned reward.

Every FinetuneConfig field is an option (its docstring is its --help); ``--preset paper`` takes the
paper's settings for the env, ``--preset cpu`` (the default) the CPU-sized ones, and options given
explicitly override the preset.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from prefdata.common.cli import example, print_json, run_cli
from prefdata.common.options import add_config_options, config_values, finite_float, nonneg_int
from prefdata.common.outputs import check_output_folder
from prefdata.queries import QUERY_METHODS
from reward_learning.online.config import METHODS, PRESETS, FinetuneConfig, preset

_KINDS = {"seed_steps": nonneg_int, "reward_min_steps": nonneg_int, "unsup_steps": nonneg_int, "reset_updates": nonneg_int,
          "rune_beta0": finite_float, "rune_rho": finite_float}
_CHOICES = {"baseline": ("none", "sac"), "query": QUERY_METHODS, "offline_labels": ("drop", "keep"),
            "reward_schedule": ("pebble", "mcp"), "agent_method": METHODS}
_REQUIRED_FIRST = ("env", "reward", "teacher", "feedback", "steps", "mixup", "interval", "baseline")


class _Renamed(argparse.Action):
    """``--method``, the agent method's option before it became ``--agent-method`` (reward-train's
    ``--method`` is the reward learner): refused with the new name, before any other check."""

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} is now --agent-method (--agent-method {values}: how the agent uses the "
                     "learned reward); --reward-method is the reward updates' learner")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pebble-finetune",
        description="Train SAC online on a learned reward (ensemble mean; the true reward is only measured), "
                    "with PEBBLE feedback sessions from a simulated B-Pref teacher, optionally MCP mixup in the "
                    "reward updates. Starts from a reward-train run (--reward-run) or from scratch with PEBBLE's "
                    "unsupervised pre-training. Writes DIR/curve.csv and curve.png, DIR/labels.h5 (the online "
                    "labels as a dataset), DIR/reward/ (the final reward run), DIR/checkpoint.safetensors, "
                    "DIR/summary.json. See docs/pebble.md.",
        epilog=example("pebble-finetune --env walker --reward-run runs/walker-mcp --teacher mistake --feedback 100 "
                       "--steps 60000 --out runs/ft"))
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--preset", choices=PRESETS, default="cpu",
                   help="base settings: 'cpu' (sized for a CPU, the defaults shown) or 'paper' (the paper's: 1M "
                        "steps, Table 1 SAC, Table 2 feedback for the env); explicit options override it "
                        "(default: cpu)")
    p.add_argument("--resume", action="store_true",
                   help="continue a killed or paused run from its checkpoint, or extend a finished one to more --steps")
    p.add_argument("--force", action="store_true", help="replace an existing run folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    names = add_config_options(
        p, FinetuneConfig, order=_REQUIRED_FIRST, kinds=_KINDS, choices=_CHOICES, unset=True,
        default_label="cpu default", flags={"reward": "--reward-run"}, aliases={"reward": "--reward"},
        metavars={"reward": "RUN", "teacher": "SPEC", "mixup": "SPEC", "env": "ENV", "sac": "PRESET",
                  "init_policy": "RUN"})
    p.add_argument("--method", action=_Renamed, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_finetune, config_fields=names)
    return p


def config_from_args(args: argparse.Namespace) -> FinetuneConfig:
    given = config_values(args, args.config_fields, given_only=True)
    env = given.get("env", FinetuneConfig.env)
    return FinetuneConfig(**{**preset(args.preset, env), **given, "command": getattr(args, "command_line", "")})


def cmd_finetune(args: argparse.Namespace) -> int:
    check_output_folder(args.out)  # before the config's checks, which import PyTorch
    config = config_from_args(args)
    from reward_learning.online.finetune import finetune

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
          f"random policy {rand['return_mean']:.1f})" + ("" if math.isnan(success) else f", success {success:.2f}"))
    print(f"outputs in {args.out}: " + ", ".join(summary["outputs"].values()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
