"""``prefdata import`` and ``prefdata export``: datasets of other projects in and out of our format."""

from __future__ import annotations

import argparse

import numpy as np

from prefdata.common.cli import example, print_json
from prefdata.common.options import add_config_options, config_values, unit_float
from prefdata.common.outputs import check_output_file


def label_noise(ds) -> list[dict]:
    """Per annotator: pairs, equal labels, and how often decided labels disagree with the true return."""
    t = ds.table
    names = [a.get("name", str(a.get("id"))) for a in ds.attrs.get("annotators") or []]
    out = []
    for k, name in enumerate(names):
        mine = t.annotator == k
        decided = mine & (t.label[:, 1] != 0.5)
        out.append({"annotator": name, "n_pairs": int(mine.sum()), "n_equal": int((mine & ~decided).sum()),
                    "n_decided": int(decided.sum()), "n_disagree_true_return": int(t.corrupted[decided].sum()),
                    "disagree_fraction": float(t.corrupted[decided].mean()) if decided.any() else None})
    return out


def annotator_agreement(ds) -> list[dict]:
    """For every two annotators, the queries (same two segments, same order) both labelled, and how
    often their decided labels disagree, e.g. Uni-RLHF's crowd against its scripted labels."""
    t = ds.table
    names = [a.get("name", str(a.get("id"))) for a in ds.attrs.get("annotators") or []]
    out = []
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            rows = {tuple(s): k for k, s in zip(np.flatnonzero(t.annotator == b), t.seg[t.annotator == b])}
            both = [(k, rows[tuple(s)]) for k, s in zip(np.flatnonzero(t.annotator == a), t.seg[t.annotator == a])
                    if tuple(s) in rows]
            if not both:
                continue
            ka, kb = np.array(both).T
            ya, yb = t.label[ka, 1], t.label[kb, 1]
            decided = (ya != 0.5) & (yb != 0.5)
            out.append({"annotators": [names[a], names[b]], "n_common": len(both), "n_both_decided": int(decided.sum()),
                        "n_disagree": int(((ya > 0.5) != (yb > 0.5))[decided].sum()),
                        "n_equal_only_first": int(((ya == 0.5) & (yb != 0.5)).sum()),
                        "n_equal_only_second": int(((ya != 0.5) & (yb == 0.5)).sum())})
    return out


def cmd_import(args: argparse.Namespace) -> int:
    from prefdata.format import load
    from prefdata.importers import import_dataset
    from prefdata.importers.interface import ImportConfig
    from prefdata.info import format_summary, summarize

    config = ImportConfig(**config_values(args, args.config_fields), command=args.command_line,
                          progress=not args.json)
    check_output_file(args.out, args.force)
    path = import_dataset(args.format, args.sources, args.out, config, force=args.force)
    with load(path) as ds:
        info = summarize(ds)
        info["has_true_reward"] = ds.attrs.get("has_true_reward")
        info["n_crossing_segments"] = ds.attrs.get("n_crossing_segments", 0)
        noise = label_noise(ds) if ds.attrs.get("has_true_reward") and len(ds) else []
        agreement = annotator_agreement(ds) if len(ds) else []
    if args.json:
        print_json({**info, "label_noise": noise, "annotator_agreement": agreement})
        return 0
    print(f"wrote {path}")
    print(format_summary(info))
    for row in noise:
        frac = "n/a" if row["disagree_fraction"] is None else f"{row['disagree_fraction']:.3f}"
        print(f"  {row['annotator']}: {row['n_pairs']} pairs, {row['n_equal']} equal, "
              f"{row['n_disagree_true_return']}/{row['n_decided']} decided labels disagree with the true return ({frac})")
    for row in agreement:
        print(f"  {row['annotators'][0]} vs {row['annotators'][1]}: {row['n_common']} common queries, "
              f"{row['n_disagree']}/{row['n_both_decided']} decided by both disagree")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from prefdata.importers import export_dataset

    if args.format == "ipl":
        check_output_file(args.out, args.force, option="OUT")
    out = export_dataset(args.dataset, args.format, args.out, force=args.force, progress=not args.json)
    if args.json:
        print_json({"dataset": args.dataset, "format": args.format, "out": out})
    else:
        print(f"wrote {out} ({args.format})")
    return 0


def register(sub) -> None:
    from prefdata.importers import EXPORT_FORMATS, FORMATS
    from prefdata.importers.interface import READERS, ImportConfig

    formats = "\n".join(f"  {name:<10} {cls.summary}" for name, cls in FORMATS.items())
    i = sub.add_parser(
        "import", help="convert a dataset of another project into our format",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Read a dataset of another project and write it as a prefdata HDF5 file. Labels are kept as "
                    "given; where true rewards exist, oracle labels and the corrupted flag are computed.\n\n"
                    f"formats:\n{formats}\n\npt and uni-rlhf take their label files (or folder) AND the D4RL-format "
                    ".hdf5 dataset they index into. Details: docs/importers.md",
        epilog=example("prefdata import ipl walker_prefs.npz --out walker-ipl.h5"))
    i.add_argument("format", choices=list(FORMATS), metavar="FORMAT", help=f"one of: {', '.join(FORMATS)}")
    i.add_argument("sources", nargs="+", metavar="SOURCE", help="files, folders or a Minari dataset id")
    i.add_argument("--out", required=True, help="output dataset file (.h5)")
    i.add_argument("--force", action="store_true", help="overwrite an existing output file")
    i.set_defaults(config_fields=add_config_options(i, ImportConfig, skip=("command", "progress"),
                                                    kinds={"heldout_fraction": unit_float},
                                                    choices={"reader": READERS}))
    i.add_argument("--json", action="store_true", help="print the summary as JSON")
    i.set_defaults(func=cmd_import)

    e = sub.add_parser(
        "export", help="write a dataset's pairs (ipl) or its pool's episodes (minari) for other projects",
        description="ipl: all pairs as one npz (obs_1, obs_2, action_1, action_2, label = P(second preferred)), "
                    "as IPL, CPL and WiseRL read it; OUT is a file. minari: the segment pool's episodes as a "
                    "Minari dataset; OUT is a dataset id, written under $MINARI_DATASETS_PATH "
                    "(default ~/.minari/datasets).",
        epilog=example("prefdata export walker.h5 --format ipl walker.npz"))
    e.add_argument("dataset", help="a prefdata dataset file")
    e.add_argument("--format", required=True, choices=EXPORT_FORMATS)
    e.add_argument("out", metavar="OUT", help="npz path (ipl) or Minari dataset id (minari)")
    e.add_argument("--force", action="store_true", help="overwrite an existing output")
    e.add_argument("--json", action="store_true", help="print the result as JSON")
    e.set_defaults(func=cmd_export)


__all__ = ["register", "label_noise", "annotator_agreement"]
