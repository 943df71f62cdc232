"""The online report (bench.reports.online) on a written results log: --only keeps the settings
asked for, in their order, and the curve table gives each evaluation's mean over seeds."""

import json
import subprocess

import numpy as np


def write_log(path, curves):
    """curves: {learner: {seed: [return at step 100, at step 200]}}."""
    lines = []
    for learner, seeds in curves.items():
        for seed, returns in seeds.items():
            metrics = {"final_return": returns[-1], "best_return": max(returns), "wall_s": 60.0,
                       **{f"return_at_{100 * (i + 1):07d}": r for i, r in enumerate(returns)}}
            lines.append(json.dumps({"status": "done", "axes": {"seed": seed, "learner": learner},
                                     "dataset": {}, "metrics": metrics, "cpu": "test cpu"}))
    path.parent.mkdir(parents=True)
    path.write_text("\n".join(lines) + "\n")


CURVES = {"pebble": {0: [10.0, 20.0], 1: [30.0, 40.0]}, "mcp": {0: [11.0, 25.0], 1: [31.0, 47.0]},
          "sac": {0: [50.0, 90.0], 1: [60.0, 100.0]}}


def report(cwd, *extra):
    cmd = ["python", "-m", "bench.reports.online", "sweep/results.jsonl", "--out", "out/r.md",
           "--figure", "out/r.png", *extra]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)


def test_only_keeps_the_settings_asked_for_in_their_order(tmp_path):
    write_log(tmp_path / "sweep" / "results.jsonl", CURVES)
    r = report(tmp_path, "--only", "learner=sac", "--only", "learner=pebble", "--reference", "learner=pebble",
               "--name", "learner=mcp", "MCP")  # a name for a setting left out is no error
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "out" / "r.md").read_text()
    tables = "\n".join(line for line in text.splitlines() if line.startswith("|"))
    assert "learner=mcp" not in tables and "MCP" not in tables and "(4 finished cells)" in text
    assert text.index("| learner=sac | 2 |") < text.index("| learner=pebble | 2 |")
    # SAC minus PEBBLE, paired by seed: 90 - 20 and 100 - 40, mean 65
    assert "| learner=sac | 2 | 65.0 [" in text
    assert (tmp_path / "out" / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_curve_table_holds_each_evaluation_mean(tmp_path):
    write_log(tmp_path / "sweep" / "results.jsonl", CURVES)
    assert report(tmp_path).returncode == 0
    text = (tmp_path / "out" / "r.md").read_text()
    rows = {line.split(" | ")[0]: line for line in text.splitlines() if line.startswith("| 100 |") or line.startswith("| 200 |")}
    for step, i in (("| 100", 0), ("| 200", 1)):
        means = [np.mean([seeds[s][i] for s in seeds]) for seeds in CURVES.values()]
        assert [float(c.split(" [")[0]) for c in rows[step].strip(" |").split(" | ")[1:]] == means


def test_bad_only_or_reference_is_one_line_and_writes_nothing(tmp_path):
    write_log(tmp_path / "sweep" / "results.jsonl", CURVES)
    r = report(tmp_path, "--only", "learner=rime")
    assert r.returncode == 2 and "--only 'learner=rime' is not a setting" in r.stderr
    r = report(tmp_path, "--only", "learner=mcp", "--reference", "learner=pebble")
    assert r.returncode == 2 and "is left out by --only" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
