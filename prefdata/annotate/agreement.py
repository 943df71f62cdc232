"""``prefdata agreement``: how far annotators agree with each other and with the oracle.

Answers are codes 0 = left (first segment better), 1 = right, 2 = equal; skips and unanswered
queries are missing. Between two raters: the share of common queries with the same answer and
Cohen's kappa (scikit-learn); among all people at once: Fleiss' kappa (statsmodels) over the
queries every one of them answered; each rater against the oracle (the true-reward comparison,
which never says equal): agreement on their left/right answers and Cohen's kappa; and the
majority vote of the people (queries with a tie have no majority) against the oracle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prefdata.annotate.collect import human_answers
from prefdata.annotate.queries import dataset_queries, oracle_answers
from prefdata.common.errors import PrefDataError
from prefdata.format import PreferenceDataset

CODES = {"left": 0, "right": 1, "equal": 2}
MISSING = -1


@dataclass
class Ratings:
    """answers: (Q, R) int8 codes per query and rater, -1 missing; names, kinds: (R,) rater names and
    'human' or 'simulated'; oracle: (Q,) int8 codes 0/1."""

    answers: np.ndarray
    names: list[str]
    kinds: list[str]
    oracle: np.ndarray


def label_codes(label: np.ndarray) -> np.ndarray:
    """(N, 2) label distributions -> (N,) int8 codes (0.5/0.5 is equal)."""
    label = np.asarray(label, dtype=np.float64)
    codes = (label[:, 1] > 0.5).astype(np.int8)
    codes[np.isclose(label[:, 1], 0.5)] = CODES["equal"]
    return codes


def ratings(ds: PreferenceDataset) -> Ratings:
    """Every rater of a dataset's queries: the /pairs table's annotators (simulated teachers, or people
    in a collected file) and the people whose answer logs lie beside the file."""
    queries = dataset_queries(ds)
    index = {(int(a), int(b)): q for q, (a, b) in enumerate(queries)}
    columns, names, kinds = [], [], []
    table = ds.table
    attrs = ds.attrs.get("annotators") or []
    for k in np.unique(table.annotator) if len(table) else []:
        rows = np.flatnonzero(table.annotator == k)
        col = np.full(len(queries), MISSING, np.int8)
        for r, code in zip(rows, label_codes(table.label[rows])):
            q = index.get((int(table.seg[r, 0]), int(table.seg[r, 1])))
            if q is not None:
                col[q] = code
        meta = attrs[k] if k < len(attrs) else {}
        columns.append(col)
        names.append(str(meta.get("name", f"annotator{k}")))
        kinds.append("human" if meta.get("kind") == "human" else "simulated")
    for name, current in human_answers(ds, queries).items():
        col = np.full(len(queries), MISSING, np.int8)
        for q, a in current.items():
            if a.answer in CODES:
                col[q] = CODES[a.answer]
        columns.append(col)
        names.append(name if name not in names else f"{name} (log)")
        kinds.append("human")
    answers = np.stack(columns, axis=1) if columns else np.zeros((len(queries), 0), np.int8)
    return Ratings(answers=answers, names=names, kinds=kinds, oracle=oracle_answers(ds, queries))


def _kappa(a: np.ndarray, b: np.ndarray) -> float | None:
    from sklearn.metrics import cohen_kappa_score

    if len(a) == 0:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        k = cohen_kappa_score(a, b, labels=[0, 1, 2])
    return None if not math.isfinite(k) else float(k)


def _pair(a: np.ndarray, b: np.ndarray) -> dict:
    both = (a != MISSING) & (b != MISSING)
    n = int(both.sum())
    return {"n": n, "agreement": float(np.mean(a[both] == b[both])) if n else None,
            "kappa": _kappa(a[both], b[both])}


def fleiss(answers: np.ndarray) -> dict:
    """Fleiss' kappa over the queries answered by every rater. answers: (Q, R) codes."""
    from statsmodels.stats.inter_rater import aggregate_raters, fleiss_kappa

    full = answers[np.all(answers != MISSING, axis=1)]
    out: dict[str, float | None] = {"n": int(len(full)), "raters": int(answers.shape[1]), "kappa": None}
    if len(full) and answers.shape[1] >= 2:
        counts, _ = aggregate_raters(full, n_cat=3)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = fleiss_kappa(counts, method="fleiss")
        out["kappa"] = float(k) if math.isfinite(k) else None
    return out


def majority(answers: np.ndarray) -> np.ndarray:
    """(Q, R) codes -> (Q,) the most common answer, -1 where none is given or the top answers tie."""
    counts = np.stack([(answers == c).sum(axis=1) for c in range(3)], axis=1)
    top = counts.max(axis=1)
    winner = counts.argmax(axis=1).astype(np.int8)
    winner[(top == 0) | ((counts == top[:, None]).sum(axis=1) > 1)] = MISSING
    return winner


def _vs_oracle(col: np.ndarray, oracle: np.ndarray) -> dict:
    given = col != MISSING
    decided = given & (col != CODES["equal"])
    return {"n_answered": int(given.sum()), "n_equal": int((col == CODES["equal"]).sum()),
            "oracle_agreement": float(np.mean(col[decided] == oracle[decided])) if decided.any() else None,
            "oracle_kappa": _kappa(col[given], oracle[given])}


def agreement(path) -> dict:
    """The agreement report of a dataset (see the module docstring)."""
    with PreferenceDataset(path) as ds:
        r = ratings(ds)
    if not r.names:
        raise PrefDataError(f"{path} has no labels yet: no /pairs rows and no answer logs beside it")
    A = r.answers
    raters = [{"name": n, "kind": k, **_vs_oracle(A[:, i], r.oracle)} for i, (n, k) in enumerate(zip(r.names, r.kinds))]
    pairwise = [{"a": r.names[i], "b": r.names[j], **_pair(A[:, i], A[:, j])}
                for i in range(len(r.names)) for j in range(i + 1, len(r.names))]
    people = [i for i, k in enumerate(r.kinds) if k == "human"]
    group = people if len(people) >= 2 else list(range(len(r.names)))
    vote = majority(A[:, people]) if people else np.full(len(A), MISSING, np.int8)
    return {
        "path": str(path), "n_queries": int(len(A)),
        "raters": raters, "pairwise": pairwise,
        "fleiss": {"over": [r.names[i] for i in group], **fleiss(A[:, group])} if len(group) >= 2 else None,
        "majority": {"over": [r.names[i] for i in people], **_vs_oracle(vote, r.oracle)} if len(people) >= 2 else None,
    }


def format_report(report: dict) -> str:
    def num(x):
        return "n/a" if x is None else f"{x:.3f}"

    lines = [f"{report['path']}: {report['n_queries']} queries", "", "each rater against the oracle:"]
    for r in report["raters"]:
        lines.append(f"  {r['name']:<20} {r['kind']:<9} answered {r['n_answered']:>5}  equal {r['n_equal']:>4}  "
                     f"agreement {num(r['oracle_agreement'])}  kappa {num(r['oracle_kappa'])}")
    if report["pairwise"]:
        lines += ["", "between raters (Cohen's kappa on the queries both answered):"]
        for p in report["pairwise"]:
            lines.append(f"  {p['a']} vs {p['b']}: n {p['n']}  agreement {num(p['agreement'])}  kappa {num(p['kappa'])}")
    if report["fleiss"]:
        f = report["fleiss"]
        lines += ["", f"Fleiss' kappa over {', '.join(f['over'])}: {num(f['kappa'])} ({f['n']} queries answered by all)"]
    if report["majority"]:
        m = report["majority"]
        lines.append(f"majority vote of {', '.join(m['over'])} against the oracle: agreement "
                     f"{num(m['oracle_agreement'])}, kappa {num(m['oracle_kappa'])} ({m['n_answered']} queries with a majority)")
    return "\n".join(lines)
