"""The policy check's report (bench.reports.policy_check) on a synthetic log: the registered test finds
a metric that drives the policy score and not one that is noise, resamples seeds with their cells,
and gives the same bytes twice."""

import json

import numpy as np
import pytest

from bench.reports import policy_check

LEARNED = ("pebble", "mcp", "coteach", "rime", "oracle", "oracle-1000")


def _log(path, seeds=10):
    rng = np.random.default_rng(0)
    lines = []
    for seed in range(seeds):
        difficulty = rng.normal(0, 5)  # a seed's dataset moves every cell of it
        for learner in ("true", "zero", *LEARNED):
            quality = rng.uniform(0, 1)
            metrics = {"policy_score_last3": {"true": 80.0, "zero": 30.0}.get(learner, 30 + 50 * quality)
                       + difficulty + rng.normal(0, 2)}
            if learner not in ("true", "zero"):
                metrics.update(spearman_episode=quality + rng.normal(0, 0.05), ece=rng.uniform(0, 1),
                               nll=1 - quality + rng.normal(0, 0.05))
            lines.append({"status": "done", "axes": {"dataset": "walker", "learner": learner, "seed": seed}, "dataset": {},
                          "metrics": metrics})
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    return path


def test_the_registered_test_finds_the_metric_that_drives_the_score_and_not_the_noise(tmp_path):
    report = policy_check.analyse([_log(tmp_path / "log.jsonl")], resamples=400)
    res = report["tasks"]["walker"]["resolution"]
    assert res["paired_seeds"] == 10 and 45 < res["gap"] < 55 and res["gap_met"]
    true = [json.loads(x)["metrics"]["policy_score_last3"] for x in (tmp_path / "log.jsonl").read_text().splitlines()
            if json.loads(x)["axes"]["learner"] == "true"]
    assert res["true_sd"] == pytest.approx(np.std(true, ddof=1)) and res["spread_met"] == (res["true_sd"] <= 5)
    rows = {r["metric"]: r for r in report["metrics"]}
    assert rows["spearman_episode"]["cells"] == 60 and rows["spearman_episode"]["seeds"] == 10
    assert rows["spearman_episode"]["rho"] > 0.8 and rows["spearman_episode"]["verdict"] == "predicts the policy"
    assert rows["spearman_episode"]["low"] <= rows["spearman_episode"]["rho"] <= rows["spearman_episode"]["high"]
    assert rows["nll"]["rho"] > 0.8  # lower is better: negated, so a good metric correlates positively
    assert rows["ece"]["verdict"] == "no association shown"
    assert rows["epic"]["verdict"] == "not computable on this task"  # a metric no cell has is reported, not dropped
    assert len(report["metrics"]) == len(policy_check.METRICS) and report["family"] == 16  # as registered
    learners = {r["learner"]: r for r in report["tasks"]["walker"]["learners"]}
    assert learners["mcp"]["paired"] == 10 and "p_holm" in learners["mcp"] and "vs_pebble" not in learners["true"]


def test_the_learners_family_is_mcp_coteach_and_rime_on_both_tasks_and_the_oracles_are_outside_it(tmp_path):
    """Holm over six comparisons (three learners, two tasks) although one task is in the logs: the
    missing three count with p = 1; oracle and oracle-1000 are compared but not corrected with them."""
    from eval.stats import holm

    report = policy_check.analyse([_log(tmp_path / "log.jsonl")], resamples=50)
    rows = {r["learner"]: r for r in report["tasks"]["walker"]["learners"]}
    assert report["versus_family"] == 6
    family = [rows[n]["p"] for n in ("mcp", "coteach", "rime")]
    assert [rows[n]["p_holm"] for n in ("mcp", "coteach", "rime")] == holm(family + [1.0, 1.0, 1.0])[:3]
    for ref in ("oracle", "oracle-1000"):
        assert "vs_pebble" in rows[ref] and "p_holm" not in rows[ref]
        assert rows[ref]["verdict"] == "reference, outside the family"
    assert all(rows[n]["verdict"] in ("no difference shown", "better than PEBBLE", "worse than PEBBLE")
               for n in ("mcp", "coteach", "rime"))
    # a learner equal to PEBBLE on every seed: no Wilcoxon p, counted with p = 1, not dropped
    lines = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    pebble = {r["axes"]["seed"]: r["metrics"]["policy_score_last3"] for r in lines if r["axes"]["learner"] == "pebble"}
    for r in lines:
        if r["axes"]["learner"] == "rime":
            r["metrics"]["policy_score_last3"] = pebble[r["axes"]["seed"]]
    (tmp_path / "same.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    same = {r["learner"]: r for r in policy_check.analyse([tmp_path / "same.jsonl"], resamples=50)["tasks"]["walker"]["learners"]}
    assert same["rime"]["vs_pebble"] == 0 and same["rime"]["p_holm"] == 1.0
    assert same["rime"]["verdict"] == "no difference shown"


def test_a_metric_that_predicts_the_policy_inversely_says_so(tmp_path):
    log = _log(tmp_path / "log.jsonl")
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    for r in lines:
        if "spearman_episode" in r["metrics"]:
            r["metrics"]["spearman_episode"] = -r["metrics"]["spearman_episode"]
            r["metrics"]["accuracy_oracle"] = None  # a null in the log reads as missing, not as an error
    log.write_text("".join(json.dumps(x) + "\n" for x in lines))
    rows = {r["metric"]: r for r in policy_check.analyse([log], resamples=400)["metrics"]}
    assert rows["spearman_episode"]["rho"] < -0.8 and rows["spearman_episode"]["verdict"] == "predicts the policy (inversely)"
    assert rows["accuracy_oracle"]["verdict"] == "not computable on this task"


def test_rescored_final_policies_give_a_resolution_table_matched_to_their_cells_by_key(tmp_path, capsys):
    log = _log(tmp_path / "log.jsonl", seeds=4)
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    for i, r in enumerate(lines):
        r["key"] = f"{i:012x}" + "f" * 52
    log.write_text("".join(json.dumps(x) + "\n" for x in lines))
    rows = [{"run": f"sweep/cells/walker-learner={r['axes']['learner']}-seed={r['axes']['seed']}-{r['key'][:12]}",
             "score": r["metrics"]["policy_score_last3"] - 2, "episodes": 100}
            for r in lines if r["axes"]["learner"] in ("true", "zero")]
    (tmp_path / "rescore.json").write_text(json.dumps({"rows": rows}))
    assert policy_check.main([str(log), "--rescore", str(tmp_path / "rescore.json"), "--resamples", "50",
                              "--out", str(tmp_path / "r.md")]) == 0
    report = policy_check.analyse([log], resamples=50, rescores=[tmp_path / "rescore.json"])
    res, again = report["tasks"]["walker"]["resolution"], report["tasks"]["walker"]["resolution_rescored"]
    assert again["true_mean"] == pytest.approx(res["true_mean"] - 2) and again["gap"] == pytest.approx(res["gap"])
    text = (tmp_path / "r.md").read_text()
    assert "rescored after the run on 100 episodes" in text and "--rescore" in text.splitlines()[2]
    from prefdata.common.errors import PrefDataError

    (tmp_path / "stray.json").write_text(json.dumps({"rows": [{"run": "cells/x-learner=true-seed=9-abcdefabcdef",
                                                               "score": 1.0, "episodes": 100}]}))
    with pytest.raises(PrefDataError, match="is no cell the report reads"):
        policy_check.analyse([log], resamples=50, rescores=[tmp_path / "stray.json"])
    (tmp_path / "null.json").write_text(json.dumps({"rows": [{**rows[0], "score": None}]}))
    with pytest.raises(PrefDataError, match="no usable score"):
        policy_check.analyse([log], resamples=50, rescores=[tmp_path / "null.json"])
    (tmp_path / "twice.json").write_text(json.dumps({"rows": rows + rows[:1]}))
    with pytest.raises(PrefDataError, match="rescored twice"):
        policy_check.analyse([log], resamples=50, rescores=[tmp_path / "twice.json"])


def test_the_report_is_the_same_bytes_twice_and_a_missing_log_is_one_line(tmp_path, capsys):
    log = _log(tmp_path / "log.jsonl", seeds=4)
    for out in ("a.md", "b.md"):
        assert policy_check.main([str(log), "--out", str(tmp_path / out), "--resamples", "200"]) == 0
    assert (tmp_path / "a.md").read_bytes() == (tmp_path / "b.md").read_bytes()
    assert "| walker | spearman_episode |" in (tmp_path / "a.md").read_text()
    from prefdata.common.errors import PrefDataError

    with pytest.raises(PrefDataError, match="no such file"):
        policy_check.main([str(tmp_path / "nope.jsonl")])


def test_a_grid_with_final_episodes_gets_a_second_resolution_reading_beside_the_verdict(tmp_path):
    log = _log(tmp_path / "log.jsonl", seeds=4)
    assert "resolution_many" not in policy_check.analyse([log], resamples=50)["tasks"]["walker"]
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    for r in lines:  # the many-episode score: the last-three one plus 3, on every cell but one
        if (r["axes"]["learner"], r["axes"]["seed"]) != ("zero", 3):
            r["metrics"]["policy_score_final_many"] = r["metrics"]["policy_score_last3"] + 3
    log.write_text("".join(json.dumps(x) + "\n" for x in lines))
    report = policy_check.analyse([log], resamples=50)
    res, many = report["tasks"]["walker"]["resolution"], report["tasks"]["walker"]["resolution_many"]
    assert many["true_mean"] == pytest.approx(res["true_mean"] + 3) and many["true_sd"] == pytest.approx(res["true_sd"])
    assert many["zero_seeds"] == 3 and many["paired_seeds"] == 3 and res["paired_seeds"] == 4  # a cell without it left out
    text = policy_check.markdown(report, ["log.jsonl"])
    assert "`policy_score_final_many`), registered beside the verdict" in text


def test_each_tasks_policy_learner_is_named_and_a_task_of_two_learners_is_refused(tmp_path):
    from prefdata.common.errors import PrefDataError

    iql, bc = _log(tmp_path / "walker.jsonl", seeds=3), _log(tmp_path / "cheetah.jsonl", seeds=3)
    lines = [json.loads(x) for x in bc.read_text().splitlines()]
    for r in lines:
        r["axes"]["dataset"] = "cheetah"
        r["config"] = {"policy": {"keep_top": 0.1, "temperature": 0.0}}
    bc.write_text("".join(json.dumps(x) + "\n" for x in lines))
    report = policy_check.analyse([iql, bc], resamples=50)
    assert report["tasks"]["walker"]["policy"] == "IQL" and report["tasks"]["cheetah"]["policy"] == "10% BC"
    text = policy_check.markdown(report, ["walker.jsonl", "cheetah.jsonl"])
    assert "| cheetah | 10% BC | 3, " in text and "## Learners on cheetah (10% BC)" in text
    assert policy_check.policy_learner({"temperature": 0.0}) == "behaviour cloning"
    assert policy_check.policy_learner({"keep_top": 0.25}) == "IQL on the top 25% of episodes"
    lines[0]["config"] = {"policy": {}}
    bc.write_text("".join(json.dumps(x) + "\n" for x in lines))
    with pytest.raises(PrefDataError, match="several policy learners on cheetah"):
        policy_check.analyse([bc], resamples=50)


def _stop_cell(sweep, learner, seed, scores):
    cell = sweep / "cells" / f"walker-learner={learner}-seed={seed}-{seed:012d}"
    policy = cell / "work" / "policy"
    policy.mkdir(parents=True)
    (cell / "cell.json").write_text(json.dumps({"axes": {"dataset": "walker", "learner": learner, "seed": seed}}))
    (policy / "summary.json").write_text('{"done": true}')
    rows = ["step,return_mean,score"] + [f"{10 * (i + 1)},0,{s}" for i, s in enumerate(scores)]
    (policy / "curve.csv").write_text("\n".join(rows) + "\n")


def test_the_stopping_table_scores_each_evaluation_by_its_last_three_and_skips_unfinished_cells(tmp_path, capsys):
    from bench.reports import policy_stop

    sweep = tmp_path / "sweep"
    _stop_cell(sweep, "true", 0, [10, 20, 30, 40])
    _stop_cell(sweep, "true", 1, [30, 40, 50, 80])
    _stop_cell(sweep, "zero", 0, [0, 0, 3, 6])
    _stop_cell(sweep, "pebble", 0, [99, 99, 99, 99])
    unfinished = sweep / "cells" / "walker-learner=zero-seed=1-x" / "work" / "policy"
    unfinished.mkdir(parents=True)
    assert policy_stop.main([str(sweep)]) == 0
    rows = capsys.readouterr().out.strip().splitlines()
    assert "2 seeds" in rows[0] and "1 seeds" in rows[0] and "1 paired" in rows[0]
    # at 30 updates: true 20 and 40 (sd 14.1), zero 1, gap 20 - 1; at 40: true 30 and 56.7, zero 3, gap 27
    assert rows[2] == "| 30 | 75% | 30.0 | 14.1 | 1.0 | 19.0 |"
    assert rows[3] == "| 40 | 100% | 43.3 | 18.9 | 3.0 | 27.0 |"
    assert len(rows) == 4
    assert policy_stop.main([str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "no cells folder" in err and len(err.strip().splitlines()) == 1
    assert policy_stop.main([str(sweep), "--last", "5"]) == 2
    assert "fewer than --last 5" in capsys.readouterr().err
    other = sweep / "cells" / "cheetah-learner=true-seed=2-x"
    (other / "work" / "policy").mkdir(parents=True)
    (other / "cell.json").write_text(json.dumps({"axes": {"dataset": "cheetah", "learner": "true", "seed": 2}}))
    (other / "work" / "policy" / "summary.json").write_text('{"done": true}')
    (other / "work" / "policy" / "curve.csv").write_text("step,return_mean,score\n10,0,1\n")
    assert policy_stop.main([str(sweep)]) == 2
    assert "several datasets" in capsys.readouterr().err


def test_a_report_of_a_grid_still_running_says_how_many_cells_have_finished(tmp_path):
    log = _log(tmp_path / "log.jsonl", seeds=4)
    lines = log.read_text().splitlines()
    pending = [{**json.loads(x), "status": "pending", "metrics": {}} for x in lines[:3]]
    log.write_text("\n".join(lines[3:] + [json.dumps(x) for x in pending]) + "\n")
    report = policy_check.analyse([log], resamples=50)
    assert report["completeness"] == {"walker": {"done": len(lines) - 3, "failed": 0, "cells": len(lines)}}
    text = policy_check.markdown(report, [str(log)])
    assert f"Cells finished: walker {len(lines) - 3} of {len(lines)}. A grid still running" in text
    done = tmp_path / "done.jsonl"  # the same cells, finished, in a second log: each counts once
    done.write_text("\n".join(lines) + "\n")
    assert f"Cells finished: walker {len(lines)} of {len(lines)}.\n" in policy_check.markdown(
        policy_check.analyse([log, done], resamples=50), [str(log), str(done)])
    log.write_text("\n".join(lines[3:] + [json.dumps({**x, "status": "failed"}) for x in pending]) + "\n")
    assert f"Cells finished: walker {len(lines) - 3} of {len(lines)} (3 failed).\n" in policy_check.markdown(
        policy_check.analyse([log], resamples=50), [str(log)])


def test_the_cost_table_reads_each_cells_wall_time_and_names_the_cpus(tmp_path):
    """Median, range and total per learner from the records' wall_s, over the cells the score tables
    read (the first log's record where two hold a cell, none without a score); a cell without wall_s
    counted as untimed, its CPU still named; tasks in the order the logs first name them."""
    def rec(learner, seed, wall, cpu="CPU A", task="walker", score=50.0):
        r = {"status": "done", "axes": {"dataset": task, "learner": learner, "seed": seed}, "dataset": {},
             "metrics": {"policy_score_last3": score}, "cpu": cpu}
        if wall is not None:
            r["wall_s"] = wall
        return json.dumps(r) + "\n"

    first = tmp_path / "a" / "results.jsonl"
    first.parent.mkdir()
    first.write_text(rec("true", 0, None, "CPU C", task="hopper") + rec("pebble", 0, 600.0) + rec("pebble", 1, 1200.0)
                     + rec("pebble", 2, 3000.0, "CPU B") + rec("true", 0, None) + rec("mcp", 0, 5000.0, score=None))
    second = tmp_path / "b" / "results.jsonl"
    second.parent.mkdir()
    second.write_text(rec("pebble", 0, 99999.0) + rec("zero", 0, 90.0))
    costs = policy_check.costs([first, second])
    assert list(costs) == ["hopper", "walker"]  # the logs' order, an untimed task included
    assert costs["hopper"] == {"cpus": ["CPU C"], "untimed": 1, "learners": {}, "total_s": 0.0}
    walker = costs["walker"]
    assert walker["learners"]["pebble"] == {"cells": 3, "median_s": 1200.0, "min_s": 600.0, "max_s": 3000.0,
                                            "total_s": 4800.0}
    assert walker["learners"]["zero"]["total_s"] == 90.0 and set(walker["learners"]) == {"pebble", "zero"}
    assert walker["untimed"] == 1 and walker["cpus"] == ["CPU A", "CPU B"] and walker["total_s"] == 4890.0
    text = policy_check.markdown(policy_check.analyse([first, second], resamples=20), [str(first), str(second)])
    cost = text.split("## Cost", 1)[1]
    assert "| walker | pebble | 3 | 20.0 | 10.0-50.0 | 80 |" in cost and "| walker | zero | 1 | 1.5 | 1.5-1.5 | 2 |" in cost
    assert "walker: 1.4 worker-hours" in cost and "CPU A, CPU B" in cost and "1 cell has no wall time" in cost
    assert "hopper: 0.0 worker-hours of cells in all (the cells' wall times summed), on CPU C; 1 cell has" in cost


def test_bootstrap_resamples_without_a_defined_rho_are_counted_and_reported(tmp_path):
    """A metric tied on all but one seed's cells: a resample that draws only tied cells has no rho,
    is left out of the interval, and the report says how many were."""
    lines = []
    for seed in range(3):
        for i, learner in enumerate(LEARNED):
            metric = 0.5 if seed < 2 else 0.1 * i  # seeds 0 and 1 tie on the metric
            lines.append({"status": "done", "axes": {"dataset": "walker", "learner": learner, "seed": seed},
                          "dataset": {}, "metrics": {"policy_score_last3": 30.0 + 10 * i + seed, "nll": metric}})
    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps(x) + "\n" for x in lines))
    report = policy_check.analyse([log], resamples=200)
    row = next(r for r in report["metrics"] if r["metric"] == "nll")
    assert 0 < row["dropped"] < 200  # P(only seeds 0 and 1 drawn) = (2/3)^3, about 59 of 200
    text = policy_check.markdown(report, [str(log)])
    assert f"walker nll ({row['dropped']})" in text
    assert all(not r.get("dropped") for r in report["metrics"] if r["metric"] != "nll")
