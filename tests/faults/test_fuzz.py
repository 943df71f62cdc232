"""Fuzzed inputs, the short version of ``tests/faults/fuzz.py``: every input of the corpus (mutants that
once gave a traceback) is now refused in one line or read whole; property-based mutations of our
HDF5 file and of an IPL npz (hypothesis) and a short seeded campaign over every reader find no
traceback, crash, hang or unbounded allocation. Each read runs in a forked child with limits."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fuzz  # noqa: E402

CORPUS = Path(__file__).parent / "corpus"
READ = ("valid", "refused")


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    """Each target's base file, built once; ``read(target, bytes)`` reads a mutant in its place."""
    built: dict[str, tuple[Path, list[str], bytes]] = {}
    root = tmp_path_factory.mktemp("fuzz")

    def read(target: str, mutant: bytes) -> tuple[str, str]:
        if target not in built:
            base, sources = fuzz.build_base(target, root / target)
            built[target] = (base, sources, base.read_bytes())
        base, sources, original = built[target]
        base.write_bytes(mutant)
        try:
            return fuzz.run_one(target, sources, timeout=20, memory_mib=2048)
        finally:
            base.write_bytes(original)

    return read


def corpus_files():
    return sorted(CORPUS.glob("*.bin"))


def test_the_corpus_covers_every_kind_of_reader():
    targets = {p.name.rsplit("-", 2)[0] for p in corpus_files()}
    assert targets == set(fuzz.TARGETS) and len(corpus_files()) >= 15


@pytest.mark.parametrize("path", corpus_files(), ids=lambda p: p.stem)
def test_a_corpus_input_is_refused_in_one_line(bases, path):
    target = path.name.rsplit("-", 2)[0]
    outcome, detail = bases(target, path.read_bytes())
    assert outcome in READ, f"{path.name}: {outcome}: {detail}"
    if outcome == "refused":
        assert detail and "\n" not in detail and "Traceback" not in detail


def test_a_short_campaign_finds_nothing():
    """(The campaign first reads each unmutated base file and stops unless it is read whole.)"""
    report = fuzz.campaign(fuzz.TARGETS, 12, 2026, None, timeout=20, memory_mib=2048, progress=False)
    findings = [f for r in report.values() for f in r["findings"]]
    assert not findings, findings[:3]
    assert sum(r["refused"] for r in report.values()) > 0  # the mutants do damage


hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

EDITS = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=12)


def edited(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for where, value in edits:
        b[int(where * len(b))] = value
    return bytes(b)


def cut(data: bytes, where: float) -> bytes:
    return data[:int(where * len(data))]


@pytest.mark.parametrize("target", ["prefdata", "ipl", "imitation"])
def test_any_bytes_edited_or_cut_are_refused_or_read(bases, target, tmp_path_factory):
    base, _ = fuzz.build_base(target, tmp_path_factory.mktemp(f"h-{target}"))
    data = base.read_bytes()

    @settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(edits=EDITS, where=st.one_of(st.none(), st.floats(0, 1)))
    def prop(edits, where):
        mutant = edited(data, edits) if where is None else cut(edited(data, edits), where)
        outcome, detail = bases(target, mutant)
        assert outcome in READ, f"{outcome}: {detail}"

    prop()


def test_the_campaign_cli_writes_findings_and_keeps_the_smallest(tmp_path, monkeypatch):
    """--out and --corpus on a target whose reader is made to fail: the finding's input is kept."""
    def broken(target, sources):
        if Path(sources[0]).read_bytes().endswith(b"MUTANT"):
            raise ZeroDivisionError("a reader bug")

    monkeypatch.setattr(fuzz, "read_as_a_user", broken)
    monkeypatch.setattr(fuzz, "mutate", lambda data, rng: data + b"MUTANT")
    code = fuzz.main(["--target", "ipl", "--n", "3", "--out", str(tmp_path / "out"), "--corpus", str(tmp_path / "c")])
    assert code == 1
    kept = list((tmp_path / "c").glob("ipl-0-*.bin"))
    assert len(kept) == 1 and (tmp_path / "out" / "findings.jsonl").read_text().count("\n") == 3
    shutil.rmtree(tmp_path / "out")
