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


def test_runs_from_an_offline_policy_get_the_labels_the_collapse_check_and_the_labels_curve(tmp_path):
    """Fine-tuned cells (an initial return, offline labels) beside from-scratch ones: the labels
    table counts both kinds, the no-collapse check reads the evaluations from 20k steps on (the
    mean over seeds against 80% of the mean initial return, each seed against 60% of its own), the
    paired difference gets a t interval, and --labels-figure draws return against online labels."""
    lines = []
    tuned = {0: (100.0, [50.0, 90.0, 85.0]), 1: (100.0, [95.0, 85.0, 55.0])}  # seed 1 ends at 55%: below 60%
    scratch = {0: [10.0, 20.0, 30.0], 1: [12.0, 22.0, 40.0]}
    for seed, (initial, returns) in tuned.items():
        m = {"final_return": returns[-1], "best_return": max(returns), "wall_s": 60.0, "initial_return": initial,
             "labels": 100.0, "queries": 100.0, "offline_labels": 500.0}
        for i, r in enumerate(returns):
            m[f"return_at_{10000 * (i + 1):07d}"] = r
            m[f"queries_at_{10000 * (i + 1):07d}"] = 40.0 * i
        lines.append(json.dumps({"status": "done", "axes": {"seed": seed, "start": "iql"}, "dataset": {}, "metrics": m}))
    for seed, returns in scratch.items():
        m = {"final_return": returns[-1], "best_return": max(returns), "wall_s": 60.0, "labels": 700.0, "queries": 700.0,
             "offline_labels": 0.0}
        for i, r in enumerate(returns):
            m[f"return_at_{10000 * (i + 1):07d}"] = r
            m[f"queries_at_{10000 * (i + 1):07d}"] = 300.0 * i
        lines.append(json.dumps({"status": "done", "axes": {"seed": seed, "start": "none"}, "dataset": {}, "metrics": m}))
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "results.jsonl").write_text("\n".join(lines) + "\n")
    r = report(tmp_path, "--reference", "start=none", "--labels-figure", "out/labels.png")
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "out" / "r.md").read_text()
    assert "| start=iql | 500 | 100 | 600 |" in text and "| start=none | 0 | 700 | 700 |" in text
    # from 20k on: the means are 87.5 (20k) and 70 (30k) of 100; the worst seed is seed 1 at 30k, 55%
    assert "| start=iql | 100.0 | 70% (30000) | 55% (seed 1, 30000) | no |" in text
    assert "| start=none |" not in text.split("No collapse")[1].split("Final return minus")[0]  # no initial policy
    from scipy.stats import t

    d = np.array([85.0 - 30.0, 55.0 - 40.0])
    half = t.ppf(0.975, 1) * d.std(ddof=1) / np.sqrt(2)
    assert f"[{d.mean() - half:.1f}, {d.mean() + half:.1f}]" in text
    assert (tmp_path / "out" / "labels.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "![return against online labels](labels.png)" in text


def test_the_collapse_check_reads_each_seed_at_all_its_evaluations_and_says_when_it_cannot():
    """A seed that collapses at an evaluation another seed lacks still fails the per-seed test; a
    setting whose initial return is missing is named, not dropped."""
    from bench.reports.online import collapse

    def cell(initial, curve):
        return {"metrics": {"initial_return": initial}, "curve": curve}

    seeds = {0: cell(100.0, {20000: 90.0, 30000: 10.0}), 1: cell(100.0, {20000: 95.0})}
    c = collapse(seeds)
    assert c["steps"] == 1 and c["mean_ratio"] == 0.925 and c["seed_ratio"] == 0.1 and (c["seed"], c["seed_step"]) == (0, 30000)
    assert c["met"] is False
    assert collapse({0: cell(None, {20000: 1.0}), 1: cell(None, {20000: 1.0})}) is None  # from scratch
    assert "missing" in collapse({0: cell(100.0, {20000: 1.0}), 1: cell(None, {20000: 1.0})})["na"]
    assert "no evaluation from step 20000" in collapse({0: cell(100.0, {10000: 1.0})})["na"]
