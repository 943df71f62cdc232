"""``reward-train DATASET --mixup beta=8 --seed 0 --out runs/NAME``: train a reward ensemble."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

from prefdata.common.cli import example, print_json, run_cli
from prefdata.common.errors import PrefDataError, naming
from prefdata.common.options import add_config_options, config_values, positive_float, unit_float
from prefdata.common.outputs import check_output_folder
from prefdata.format import load as load_dataset
from reward_learning.config import ENSEMBLE_MODES, SCHEDULES, TrainConfig

_KINDS = {"lr": positive_float, "early_stop_acc": unit_float, "val_fraction": unit_float}
_CHOICES = {"schedule": SCHEDULES, "ensemble": ENSEMBLE_MODES}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reward-train", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train a reward-model ensemble on a prefdata preference dataset: PEBBLE's update "
                    "(--mixup none) or MCP (--mixup beta=8). Writes a run folder (config.json, "
                    "metrics.jsonl, checkpoint, weights.safetensors, summary.json).",
        epilog=example("reward-train datasets/walker-mistake.h5 --mixup beta=8 --seed 0 --out runs/walker-mcp"))
    p.add_argument("dataset", help="a prefdata HDF5 dataset")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write (e.g. runs/NAME)")
    p.add_argument("--resume", action="store_true", help="continue a killed run from its last epoch checkpoint")
    p.add_argument("--force", action="store_true", help="replace an existing run folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_config_options(p, TrainConfig, kinds=_KINDS, choices=_CHOICES,
                       metavars={"mixup": "SPEC", "device": "DEVICE", "annotators": "WHO"})
    p.add_argument("--surf", default=None, help=argparse.SUPPRESS)  # refused: SURF's settings go in --method
    p.set_defaults(func=cmd_train)
    return p


def cmd_train(args: argparse.Namespace) -> int:
    if args.surf is not None:
        raise PrefDataError(f"--surf: SURF's settings are given in --method only, e.g. --method surf,{args.surf}")
    # The file and the folder first: these refusals need no PyTorch, which the config's methods import.
    check_output_folder(args.out)
    with naming(args.dataset), load_dataset(args.dataset):
        pass
    values = config_values(args, [f.name for f in fields(TrainConfig) if f.name != "command"])
    config = TrainConfig(**values, command=args.command_line)
    from reward_learning.trainer import train

    try:
        out = train(args.dataset, config, args.out, resume=args.resume, progress=not args.json, force=args.force)
    except KeyboardInterrupt:
        print(f"interrupted; {args.out} is incomplete: rerun with --resume to continue from its last "
              "finished epoch", file=sys.stderr)
        return 130
    summary = json.loads((Path(out) / "summary.json").read_text())
    if args.json:
        print_json({"run": str(out), **summary})
    else:
        final = summary["final"]
        print(f"wrote {out}: {summary['steps']} steps, {summary['epochs']} epochs ({summary['stopped']})")
        for key in ("train_loss", "train_acc", "val_loss", "val_acc", "val_oracle_acc"):
            value = final.get(key)
            print(f"  {key:<16} {'-' if value is None else f'{value:.4f}'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    parser.set_defaults(command_line=shlex.join(["reward-train", *(sys.argv[1:] if argv is None else argv)]))
    return run_cli(parser, argv)


if __name__ == "__main__":
    sys.exit(main())
