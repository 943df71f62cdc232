"""The robustness benchmark's cell and report on a tiny synthetic grid, run as a user runs them."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from bench.cells.robustness import split_learner
from bench.reports.robustness import matched_smoothing, p_text
from eval.stats import holm
from prefdata.common.machine import cpu_name

GRID = """
[sweep]
name = "tiny"
out = "out"
cell = "bench.cells.robustness"

[[datasets]]
env = "synthetic"
n = 60
episodes = 4
heldout = 8

[grid]
teacher = ["mistake,eps=0.3", "gap,eps=0.2"]
learner = ["pebble", "mcp", "gce"]
seed = [0, 1]
data_seed = ["seed"]

[train]
hidden = 8
layers = 2
schedule = "mcp"
epochs = 16

[eval]
n_pairs = 100
"""


def test_learner_spelling():
    assert split_learner("pebble") == ("pebble", "none")
    assert split_learner("mcp") == ("pebble", "mcp")
    assert split_learner("surf+mcp") == ("surf", "mcp")
    assert split_learner("gce,q=0.7") == ("gce,q=0.7", "none")
    assert split_learner("pebble+beta=auto,lambda=per-pair") == ("pebble", "beta=auto,lambda=per-pair")


def test_matched_smoothing_solves_the_entropy_equation():
    def h(x):
        return -(x * math.log(x) + (1 - x) * math.log(1 - x))
    a8, a05 = matched_smoothing(8.0), matched_smoothing(0.5)
    assert a8 == pytest.approx(0.0393, abs=1e-4) and a05 == pytest.approx(0.0196, abs=1e-4)
    # E[H(lambda)] for Beta(1, 1) is 1/2 nat exactly, so H(alpha) must be 0.5 * 0.5 * 0.5
    assert h(matched_smoothing(1.0)) == pytest.approx(0.125, rel=1e-6)


def test_holm_by_hand():
    np.testing.assert_allclose(holm([0.01, 0.04, float("nan"), 0.03])[:2], [0.03, 0.06])
    assert math.isnan(holm([0.01, 0.04, float("nan"), 0.03])[2])


@pytest.mark.slow
def test_tiny_grid_runs_and_reports(tmp_path):
    (tmp_path / "grid.toml").write_text(GRID)
    done = subprocess.run(["reward-sweep", "grid.toml", "--workers", "1"], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    records = [json.loads(x) for x in (tmp_path / "out" / "results.jsonl").read_text().splitlines()]
    assert len(records) == 12 and all(r["status"] == "done" for r in records)
    assert {r["cpu"] for r in records} == {cpu_name()}  # every record names the machine it ran on
    m = records[0]["metrics"]
    for key in ("spearman_episode", "early_spearman_episode", "middle_spearman_episode", "best_spearman_episode",
                "memorized_frac", "memorized_frac_at_10", "spearman_q1", "ece_labels"):
        assert key in m
    assert m["best_spearman_episode"] >= max(m["spearman_episode"], m["early_spearman_episode"])
    assert 0 <= m["memorized_frac"] <= 1
    by = {(r["axes"]["teacher"], r["axes"]["learner"], r["axes"]["seed"]): r for r in records}
    # paired seeds: learners of one seed and teacher train on the very same dataset file
    assert by[("gap,eps=0.2", "pebble", 1)]["dataset_file"] == by[("gap,eps=0.2", "gce", 1)]["dataset_file"]
    report = subprocess.run([sys.executable, "-m", "bench.reports.robustness", "out/results.jsonl",
                             "--out", "docs/results.md", "--figures", "docs/figures"], cwd=tmp_path,
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr[-2000:]
    text = (tmp_path / "docs" / "results.md").read_text()
    assert "Memorisation" in text and "| synthetic 2x8 | 60 | mistake,eps=0.3 |" in text  # the task with its members' size
    assert "(docs/figures" not in text and "](figures/memorized_frac.png)" in text
    png = (tmp_path / "docs" / "figures" / "memorized_frac.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_p_values_below_what_the_table_shows_read_as_a_bound():
    assert p_text(0.0312) == "p 0.031" and p_text(0.001) == "p 0.001"
    assert p_text(0.0004) == "p < 0.001" and p_text(0.0) == "p < 0.001" and p_text(0.004, 2) == "p < 0.01"
    assert p_text(float("nan")) == "p –"


def test_report_refuses_a_missing_log(tmp_path):
    out = subprocess.run([sys.executable, "-m", "bench.reports.robustness", "nope.jsonl"], cwd=tmp_path,
                         capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "nope.jsonl" in out.stderr
    assert not any(tmp_path.iterdir())


def test_the_noise_figure_draws_each_learner_against_eps(tmp_path):
    from bench.reports.robustness import plot_noise, teacher_eps

    assert teacher_eps("mistake,eps=0.2") == ("mistake", 0.2)
    assert teacher_eps("oracle") is None and teacher_eps("stochastic,beta=1") is None
    rng = np.random.default_rng(0)
    records = [{"env": "walker 3x256", "n": 100, "teacher": f"mistake,eps={eps}", "learner": learner, "seed": seed,
                "spearman_episode": 0.9 - eps + 0.01 * rng.standard_normal(), "accuracy_oracle": 0.9 - eps / 2,
                "ece": 0.05 + eps} for eps in (0, 0.1, 0.2, 0.3) for learner in ("pebble", "mcp") for seed in range(4)]
    (path,) = plot_noise(records, tmp_path)
    assert path.name == "noise.png" and path.read_bytes()[:4] == b"\x89PNG"
    two_levels = [r for r in records if r["teacher"] in ("mistake,eps=0", "mistake,eps=0.1")]
    assert plot_noise(two_levels, tmp_path / "none") == []


def _record(learner: str, seed: int, **metrics) -> dict:
    return {"status": "done", "axes": {"teacher": "mistake,eps=0.2", "learner": learner, "seed": seed},
            "dataset": {"name": "walker", "pool": {"env": "walker", "n": 100}}, "wall_s": 60.0,
            "config": {"train": {"layers": 3, "hidden": 64}}, "metrics": metrics}


def _run_report(tmp_path, logs: dict[str, list[dict]], *args: str) -> str:
    """Write each log as NAME/results.jsonl, run the report CLI from tmp_path, return r.md."""
    for name, rows in logs.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = subprocess.run([sys.executable, "-m", "bench.reports.robustness", *args, "--out", "r.md",
                          "--figures", "figs"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return (tmp_path / "r.md").read_text()


def test_a_policy_log_gets_its_own_section_and_is_not_pooled(tmp_path):
    """Same (task, labels, teacher) in both logs: the policy grid's cells stay out of the robustness
    tables and the robustness grid's stay out of the policy section; the paired differences are the
    ones planted (MCP: +10 score, -0.1 Spearman on every seed)."""
    rob = [_record("pebble", s, spearman_episode=0.9, memorized_frac=0.5) for s in range(5)]
    pol = [_record(learner, s, spearman_episode=(0.5 if learner == "pebble" else 0.4) + 0.01 * s,
                   policy_score=(50.0 if learner == "pebble" else 60.0) + s, policy_return=400.0 + s,
                   memorized_frac=0.7) for learner in ("pebble", "mcp") for s in range(5)]
    for r in pol[:7]:
        r["cpu"] = "CPU A (AVX2, 2 logical cores)"
    text = _run_report(tmp_path, {"rob": rob, "pol": pol}, "rob/results.jsonl", "--policy", "pol/results.jsonl")
    tables, section = text.split("## What the reward trains")
    assert "0.70" not in tables.split("### Memorisation")[1].split("###")[0]  # policy cells not in the tables
    assert "| walker 3x64 | 100 | mistake,eps=0.2 | pebble | 5 | 0.520 | 52.0 | 402.0 | (baseline)" in section
    mcp = next(line for line in section.splitlines() if "| mcp |" in line)
    assert "| 0.420 | 62.0 | 402.0 |" in mcp and "-0.100 [-0.100, -0.100]" in mcp and "10.0 [10.0, 10.0]" in mcp
    assert "rank correlation between the reward's Spearman and its policy's score" in section
    assert "`rob/results.jsonl`, `pol/results.jsonl` (15 finished cells)" in tables
    # the CPUs the cells ran on, counted: the policy section's cells, then the robustness grid's
    assert "Cells by CPU: CPU A (AVX2, 2 logical cores): 7; not recorded (logged before a cell's record named its CPU): 3." in section
    assert "Cells by CPU: not recorded (logged before a cell's record named its CPU): 5." in tables


def test_the_cpu_is_named_from_its_model_and_flags():
    text = "processor\t: 0\nmodel name\t: Some CPU @ 2.00GHz\nflags\t\t: fpu sse2 avx avx2 fma\n"
    assert cpu_name(text).startswith("Some CPU @ 2.00GHz (AVX2, ")
    assert "(AVX-512, " in cpu_name(text.replace("fma", "fma avx512f"))
    assert "(no AVX2, " in cpu_name(text.replace("avx2 ", ""))
    assert cpu_name("").startswith("unknown CPU (no AVX2, ")  # no model name line: said so, not guessed


def test_the_memorisation_table_says_when_pebble_reached_the_regime():
    """PEBBLE's curve crosses 0.8 at the third tenth of 300 epochs on seed 0 and the fifth on seed 1,
    never on seed 2: the column reads 2 of 3, median and latest bound; the first tenth counts too."""
    from bench.reports.robustness import epochs_to_memorise, memorisation_section

    def curve(first: int | None) -> dict:
        return {f"memorized_frac_at_{i:02d}": (0.9 if first is not None and i >= first else 0.5) for i in range(1, 11)}

    records = [{"env": "walker 3x256", "n": 100, "teacher": "mistake,eps=0.2", "learner": "pebble", "seed": s,
                "epochs": 300.0, "memorized_frac": 0.9 if first else 0.5, **curve(first)}
               for s, first in enumerate((3, 5, None))]
    assert [epochs_to_memorise(r) for r in records[:2]] == [90.0, 150.0] and math.isnan(epochs_to_memorise(records[2]))
    assert epochs_to_memorise({"epochs": 301.0, **curve(1)}) == 31.0
    row = next(line for line in memorisation_section(records).splitlines() if line.startswith("| walker"))
    assert row == "| walker 3x256 | 100 | mistake,eps=0.2 | 0.77 [0.50] | 2 of 3, by epoch 120 [150] |"


def test_noise_logs_get_their_own_tables_and_each_network_size_its_own_holm_family(tmp_path):
    """Headline cells at eps 0.2 (3 x 256 and 3 x 64), a noise log at eps 0, 0.1 and 0.3 (3 x 256):
    MCP is PEBBLE + 0.05 on every seed, so each comparison has Wilcoxon p = 2/1024. The headline
    3 x 256 table is a family of 2 (mcp, smooth), the 3 x 64 one of 1, the noise tables of 4 (the four
    levels, eps 0.2 taken from the headline log): every adjusted p stays below 0.05, which one pooled
    family of 7 would not allow. The noise levels stay out of the headline tables."""
    def cell(learner, seed, eps, hidden, bump):
        base = 0.9 - eps + 0.01 * seed
        r = _record(learner, seed, spearman_episode=base + bump, accuracy_oracle=base + bump, ece=0.2 - bump,
                    memorized_frac=1.0 if eps else float("nan"))
        r["axes"]["teacher"] = f"mistake,eps={eps}"
        r["config"]["train"]["hidden"] = hidden
        return r

    learners = {"pebble": 0.0, "mcp": 0.05, "smooth": -0.05}
    head = [cell(x, s, 0.2, h, b) for h in (256, 64) for x, b in learners.items() for s in range(10)
            if h == 256 or x != "smooth"]
    noise = [cell(x, s, eps, 256, learners[x]) for eps in (0, 0.1, 0.3) for x in ("pebble", "mcp") for s in range(10)]
    text = _run_report(tmp_path, {"head": head, "noise": noise}, "head/results.jsonl", "--noise", "noise/results.jsonl")
    tables, sweep = text.split("## The noise sweep")
    spearman = tables.split("### Spearman")[1].split("###")[0]
    big, small = spearman.split("Members of 3x64:")[0], spearman.split("Members of 3x64:")[1]
    assert "over the 2 comparisons of this table" in big and "over the 1 comparisons of this table" in small
    assert "eps=0.1" not in spearman and "eps=0.3" not in spearman
    assert "| walker 3x256 | 100 | mistake,eps=0.2 | 0.745 | **0.050** [0.050, 0.050] (p 0.002; 0.00)" in big
    noise_spearman = sweep.split("### Spearman")[1].split("###")[0]
    assert "over the 4 comparisons of this table" in noise_spearman and "smooth" not in noise_spearman
    rows = [line.split(" | ")[2] for line in noise_spearman.splitlines() if line.startswith("| walker")]
    assert rows == ["mistake,eps=0", "mistake,eps=0.1", "mistake,eps=0.2", "mistake,eps=0.3"]
    assert noise_spearman.count("**0.050**") == 4
    assert "(110 finished cells)" in tables and (tmp_path / "figs" / "noise.png").read_bytes()[:4] == b"\x89PNG"
    assert "![noise](figs/noise.png)" in text


def test_a_cells_intervals_do_not_move_when_another_log_joins_the_report(tmp_path):
    """Walker alone, then door-open's log given first beside it: walker's rows keep every mean and CI
    (each comparison has its own bootstrap stream); only the Holm column may change, as the family
    grows. With one stream shared by the whole report, door-open's resamples would come first."""
    rng = np.random.default_rng(3)

    def log(env):
        rows = []
        for s in range(8):
            base = float(rng.uniform(0.4, 0.9))
            for learner in ("pebble", "mcp", "rime"):
                bump = 0.0 if learner == "pebble" else float(rng.normal(0.02, 0.05))
                r = _record(learner, s, spearman_episode=base + bump, accuracy_oracle=base + bump / 2,
                            ece=0.2 - bump / 3, memorized_frac=0.9)
                r["dataset"] = {"name": env, "pool": {"env": env, "n": 100}}
                rows.append(r)
        return rows

    walker, door = log("walker"), log("door-open")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    alone = _run_report(tmp_path / "a", {"walker": walker}, "walker/results.jsonl")
    both = _run_report(tmp_path / "b", {"door": door, "walker": walker}, "door/results.jsonl", "walker/results.jsonl")

    def walker_rows(text):  # every walker row of every table, without its Holm-adjusted p
        return [[cell.rsplit(";", 1)[0] for cell in line.split(" | ")] for line in text.splitlines()
                if line.startswith("| walker")]

    assert len(walker_rows(alone)) >= 4 and walker_rows(alone) == walker_rows(both)
    assert "| door-open 3x64 |" in both and "[" in walker_rows(alone)[1][4]
