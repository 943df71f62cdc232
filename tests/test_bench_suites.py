"""reward-bench's suites without training: the policy suite's grid, and the reproduction verdict."""

import pytest

from bench import suite


def _cell(seed: int, value: float, cpu: str | None, learner: str = "pebble") -> dict:
    record = {"axes": {"dataset": "walker", "teacher": "mistake,eps=0.2", "seed": seed, "learner": learner},
              "metrics": {"spearman_episode": value, "ece": 0.1}}
    if cpu is not None:
        record["cpu"] = cpu
    return record


def test_the_policy_suite_puts_the_learner_on_the_policy_checks_grid_and_pairs_its_policy_score(tmp_path):
    s = suite.SUITES["policy"]
    assert "policy_score_last3" in s.metrics and set(suite.METRICS) <= set(s.metrics)
    (part,) = s.parts
    grid, doc = suite.part_grid(part, "pebble", 2, tmp_path)
    assert doc["grid"]["learner"] == ["pebble"] and doc["grid"]["seed"] == [0, 1]
    assert len(grid.cells) == 2
    for cell in grid.cells:
        assert cell.config["learner"] == "pebble"
        assert cell.config["policy"]["normalize_obs"] is True and cell.config["policy"]["steps"] == 100000
    assert grid.cells[0].dataset.key != grid.cells[1].dataset.key  # each seed its own dataset


@pytest.mark.parametrize("mine, cpu, verdict", [
    (0.5, "A", "reproduced bit for bit"),
    (0.5 + 1e-9, "A", "NOT reproduced: 1 metric(s) off (walker/mistake,eps=0.2/seed 0 spearman_episode)"),
    (0.5 + 0.004, None, "reproduced within the tolerance 0.01"),
    (0.5 + 0.004, "B", "reproduced within the tolerance 0.01"),
    (0.5 + 0.02, "B", "NOT reproduced: 1 metric(s) off"),
])
def test_the_reproduction_verdict_asks_bits_on_the_same_cpu_and_the_tolerance_elsewhere(mine, cpu, verdict):
    committed = [_cell(0, 0.5, cpu), _cell(0, 0.9, "A", learner="mcp")]
    got = suite._reproduction([_cell(0, mine, "A")], committed, "pebble", ("spearman_episode", "ece"), "A")
    assert got["cells"] == 1 and got["verdict"].startswith(verdict)
    assert got["max_abs_difference"] == pytest.approx(abs(mine - 0.5))


def test_nan_and_off_scale_metrics_in_the_reproduction_verdict():
    nan = float("nan")
    committed = [{**_cell(0, nan, "B"), "metrics": {"spearman_episode": nan, "policy_score_last3": 60.0}}]
    mine = [{**_cell(0, nan, "A"), "metrics": {"spearman_episode": nan, "policy_score_last3": 63.0}}]
    got = suite._reproduction(mine, committed, "pebble", ("spearman_episode", "policy_score_last3"), "A")
    assert got["verdict"].startswith("reproduced within")  # two NaNs agree; 3 points are inside the score's 5
    mine[0]["metrics"]["spearman_episode"] = 0.5  # one NaN against a number is a mismatch
    got = suite._reproduction(mine, committed, "pebble", ("spearman_episode", "policy_score_last3"), "A")
    assert got["verdict"].startswith("NOT reproduced")


def test_no_reproduction_where_the_learner_is_not_committed():
    assert suite._reproduction([_cell(0, 0.5, "A", "new")], [_cell(0, 0.5, "A")], "new", ("ece",), "A") is None
