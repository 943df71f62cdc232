"""``prefdata collect``: people's answers -> a labelled dataset of our format, for reward-train.

One /pairs row per (query, annotator) answer that is not a skip, sorted by query then annotator;
``annotator`` indexes the ``annotators`` attribute, whose entries are
``{"id", "name", "kind": "human", "params": {}, "thresholds": {}, "n_answers", "n_skipped"}``.
``oracle_label`` is the perfectly rational label from the true rewards and ``corrupted`` marks a
left/right answer that disagrees with it. The pool, held-out episodes, segments and /queries are
copied unchanged, so the output can be annotated further or compared again.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefdata.annotate.answers import LABELS, Answer, annotation_dir, annotator_logs, queries_fingerprint, read_log
from prefdata.annotate.queries import dataset_queries, oracle_answers
from prefdata.common.atomic import check_writable
from prefdata.common.errors import PrefDataError
from prefdata.format import PairTable, PreferenceDataset, write_dataset
from prefdata.teachers import one_hot

_DERIVED = ("format", "schema_version", "package_version", "obs_dim", "act_dim", "n_pairs", "n_segments",
            "n_pool_episodes", "n_heldout_episodes")


def human_answers(ds: PreferenceDataset, queries: np.ndarray, names: Sequence[str] | None = None,
                  folder: str | os.PathLike | None = None) -> dict[str, dict[int, Answer]]:
    """Each annotator's current answers to a dataset's queries, from the logs beside it.
    Logs written for other queries (another fingerprint) are refused by name."""
    folder = Path(folder) if folder else annotation_dir(ds.path)
    logs = annotator_logs(folder)
    if names:
        missing = [n for n in names if n not in logs]
        if missing:
            raise PrefDataError(f"no answers from {', '.join(missing)} in {folder} "
                                f"(annotators there: {', '.join(logs) or 'none'})")
        logs = {n: logs[n] for n in names}
    fingerprint = queries_fingerprint(queries, *ds.segment_index, ds.segment_length)
    out = {}
    for name, path in logs.items():
        header, current, _ = read_log(path)
        if header.get("fingerprint") != fingerprint:
            raise PrefDataError(f"{path} holds answers to other queries than {ds.path.name}'s")
        bad = [q for q in current if not 0 <= q < len(queries)]
        if bad:
            raise PrefDataError(f"{path}: answers to queries that do not exist: {bad[:5]}")
        out[name] = current
    return out


def collect(dataset: str | os.PathLike, out: str | os.PathLike, annotators: Sequence[str] | None = None,
            force: bool = False, command: str = "") -> Path:
    """Write the answers given to ``dataset``'s queries as a labelled dataset ``out``."""
    out = check_writable(out, force)
    if Path(dataset).resolve() == Path(out).resolve():
        raise PrefDataError("collect: the output must be a different file from the input")
    with PreferenceDataset(dataset) as ds:
        queries = dataset_queries(ds)
        answers = human_answers(ds, queries, annotators)
        if not answers:
            raise PrefDataError(f"no answers for {ds.path} yet (looked in {annotation_dir(ds.path)}); "
                                "run `prefdata annotate` first")
        oracle = one_hot(oracle_answers(ds, queries).astype(bool))
        rows = sorted((q, k, a.answer) for k, current in enumerate(answers.values())
                      for q, a in current.items() if a.answer != "skip")
        if not rows:
            raise PrefDataError(f"every answer to {ds.path} so far is a skip; there are no labels to collect")
        q_idx = np.array([r[0] for r in rows], np.int64)
        label = np.array([LABELS[r[2]] for r in rows], np.float32)
        equal = np.array([r[2] == "equal" for r in rows])
        table = PairTable(seg=queries[q_idx], label=label, oracle_label=oracle[q_idx],
                          corrupted=~equal & (np.argmax(label, 1) != np.argmax(oracle[q_idx], 1)),
                          annotator=np.array([r[1] for r in rows], np.int32))
        people: list[dict] = [{"id": k, "name": name, "kind": "human", "params": {}, "thresholds": {},
                   "n_answers": sum(a.answer != "skip" for a in current.values()),
                   "n_skipped": sum(a.answer == "skip" for a in current.values())}
                  for k, (name, current) in enumerate(answers.items())]
        times = sorted(a.time for current in answers.values() for a in current.values())
        attrs = {k: v for k, v in ds.attrs.items() if k not in _DERIVED}
        attrs.update({
            "teacher": "human(" + ";".join(answers) + ")", "annotators": people, "crowd_mode": "human",
            "n_queries": len(queries), "n_skipped": sum(p["n_skipped"] for p in people),
            "labelled_from": str(dataset), "labelled_from_teacher": ds.attrs.get("teacher"),
            "annotation": {"first_answer": times[0], "last_answer": times[-1], "n_rows": len(rows)},
            "command": command or "prefdata.annotate.collect.collect (Python API)",
        })
        heldout = ds.heldout if ds.has_heldout else None
        episode, start = ds.segment_index
        return write_dataset(out, ds.pool, heldout, episode, start, table, attrs, force=force, queries=queries)
