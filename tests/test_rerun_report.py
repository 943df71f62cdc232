"""bench.reports.rerun: cells trained again (``reward-sweep adopt --rerun``) against their logged results."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bench.reports import rerun
from tests.test_sweep import toy_grid

ROOT = Path(__file__).resolve().parents[1]


def _record(key: str, label: str, metrics: dict, **extra) -> dict:
    return {"key": key, "label": label, "status": "done", "axes": {"seed": 0}, "dataset": {}, "metrics": metrics,
            **extra}


def _write(path: Path, records: list[dict]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


def test_identical_and_different_values_are_told_apart(tmp_path, capsys):
    logged = _write(tmp_path / "logged.jsonl", [
        _record("a" * 64, "cell-a", {"score": 20.9, "steps": 100}, cpu="AVX2 machine"),
        _record("b" * 64, "cell-b", {"score": 8.8, "steps": 100}, cpu="AVX2 machine"),
        _record("c" * 64, "cell-c", {"score": 50.0, "steps": 100}, cpu="AVX2 machine")])
    again = _write(tmp_path / "rerun.jsonl", [
        _record("a" * 64, "cell-a", {"score": 20.9, "steps": 100}, cpu="AVX-512 machine"),
        _record("b" * 64, "cell-b", {"score": 9.3, "steps": 100}, cpu="AVX-512 machine"),
        _record("c" * 64, "cell-c", {"score": 50.0, "steps": 100}, adopted_from="logged.jsonl"),  # not trained here
        {"key": "d" * 64, "status": "pending"}])
    matched, new = rerun.pairs(logged, again)
    assert new == []
    result = rerun.compare(matched)
    assert result["metrics"] == ["score", "steps"]
    assert result["summary"]["score"]["cells"] == 2 and result["summary"]["score"]["identical"] == 1
    assert result["summary"]["score"]["max_abs_difference"] == pytest.approx(0.5)
    assert result["summary"]["steps"] == {"cells": 2, "identical": 2, "max_abs_difference": 0}
    # Bit for bit: -0.0 is not 0.0, and an int is not the float of the same value (the log's text
    # differs); any NaN matches any NaN.
    assert not rerun.same_value(-0.0, 0.0) and not rerun.same_value(100, 100.0)
    assert rerun.same_value(float("nan"), float("nan")) and rerun.same_value(0.1 + 0.2, 0.30000000000000004)

    out = tmp_path / "report.md"
    assert rerun.main([str(logged), str(again), "--metric", "score", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text == out.read_text()
    assert "## score: 1 of 2 identical, largest difference 0.5" in text
    assert "| cell-a | 20.9000 | 20.9000 | identical | AVX2 machine | AVX-512 machine |" in text
    assert "| cell-b | 8.8000 | 9.3000 | 0.5 |" in text and "cell-c" not in text
    assert rerun.main([str(logged), str(again), "--out", str(out)]) == 2  # exists: needs --force
    assert "already exists" in capsys.readouterr().err


def test_cells_new_to_the_rerun_are_listed_and_a_type_change_is_named(tmp_path, capsys):
    logged = _write(tmp_path / "logged.jsonl", [_record("a" * 64, "cell-a", {"score": 100})])
    again = _write(tmp_path / "rerun.jsonl", [_record("a" * 64, "cell-a", {"score": 100.0}),
                                             _record("e" * 64, "cell-e", {"score": 3.0})])
    assert rerun.main([str(logged), str(again)]) == 0
    text = capsys.readouterr().out
    assert "not recorded as done in" in text and "1 cells, cell-e." in text
    assert "## score: 0 of 1 identical\n" in text and "| 0 (int logged, float rerun) |" in text


@pytest.mark.parametrize("records, message", [
    ([_record("a" * 64, "cell-a", {"score": 1.0}, adopted_from="x")], "no cell trained there that"),
    ([_record("e" * 64, "cell-e", {"score": 1.0})], "no cell trained there that"),
    ([_record("a" * 64, "cell-a", {"score": 1.0}, host="h", pid=7, wall_s=9.5)], "are the logged runs themselves"),
    ([_record("a" * 64, "cell-a", {"other": 1.0})], "share no numeric metric"),
    ([{"key": "a" * 64, "status": "done", "axes": {"seed": 0}, "dataset": {}}], "no field metrics")])
def test_a_rerun_log_that_matches_nothing_is_refused(tmp_path, capsys, records, message):
    logged = _write(tmp_path / "logged.jsonl", [_record("a" * 64, "cell-a", {"score": 1.0}, host="h", pid=7, wall_s=9.5)])
    again = _write(tmp_path / "rerun.jsonl", records)
    assert rerun.main([str(logged), str(again), "--out", str(tmp_path / "r.md")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.md").exists()


@pytest.mark.slow
def test_a_rerun_through_the_commands_reproduces_its_cells(tmp_path):
    """As a user runs it, from a working folder with relative paths: sweep, commit the log, adopt it
    with ``--rerun`` in a fresh folder, run again, compare. Same machine: every value identical."""
    grid = toy_grid(tmp_path, seeds=(0, 1))
    bin_dir = Path(sys.executable).parent

    def run(*argv: str) -> str:
        exe = shutil.which(argv[0], path=str(bin_dir)) or argv[0]
        done = subprocess.run([exe, *argv[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                              env={"PATH": f"{bin_dir}:/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
        assert done.returncode == 0, done.stderr
        return done.stdout

    run("reward-sweep", grid.name, "--out", "first")
    shutil.copy(tmp_path / "first" / "results.jsonl", tmp_path / "committed.jsonl")
    out = run("reward-sweep", "adopt", grid.name, "committed.jsonl", "--rerun", "seed=1", "--out", "again")
    assert "2 left to run again" in out
    run("reward-sweep", grid.name, "--out", "again")
    report = run(sys.executable, "-m", "bench.reports.rerun", "committed.jsonl", "again/results.jsonl")
    lines = [line for line in report.splitlines() if line.startswith("## ")]
    assert lines and all(": 2 of 2 identical" in line for line in lines), report
    assert report.count("seed=1") >= 2 and "seed=0" not in report
