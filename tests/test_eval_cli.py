"""reward-eval and reward-eval compare on tiny real runs trained on synthetic data."""

import json
import shutil

import pytest

from eval.cli import main
from prefdata.generate import GenerateConfig, generate
from prefdata.synthetic import SyntheticSource
from prefdata.teachers import Annotator, parse_teacher
from reward_learning import TrainConfig, train


def _dataset(path, obs_dim=8, heldout=20, seed=0):
    params = parse_teacher("mistake")
    config = GenerateConfig(n_pairs=150, annotators=[Annotator(params.name, params)], n_pool_episodes=4,
                            n_heldout=heldout, seed=seed)
    return generate(SyntheticSource(obs_dim=obs_dim, episode_length=60), config, path)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval_cli")
    data = _dataset(root / "d.h5")
    out = []
    for seed in (0, 1):
        for mixup in ("none", "beta=8"):
            config = TrainConfig(hidden=16, layers=2, members=2, epochs=3, schedule="mcp", mixup=mixup, seed=seed)
            out.append(train(data, config, root / f"run-{mixup}-{seed}"))
    return root, data, out


@pytest.mark.slow
def test_evaluate_cli_json_and_plots(runs, tmp_path, capsys):
    _, data, run_dirs = runs
    assert main([str(run_dirs[0]), "--dataset", str(data), "--json", "--pairs", "300",
                 "--plots", str(tmp_path / "fig")]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("spearman_episode", "pearson_episode", "spearman_step", "accuracy_oracle", "accuracy_labels",
                "ece", "ece_bins", "nll", "brier", "n_episodes", "n_pairs"):
        assert key in r
    assert r["n_episodes"] == 20 and r["n_pairs"] == 300 and r["ece_bins"] == 10
    assert r["method"] == "none" and r["same_dataset"]
    assert (tmp_path / "fig" / "reliability.png").stat().st_size > 1000
    assert (tmp_path / "fig" / "returns.png").stat().st_size > 1000
    # the figures are not overwritten without --force
    assert main([str(run_dirs[0]), "--dataset", str(data), "--plots", str(tmp_path / "fig")]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.slow  # plots every metric: several seconds
def test_compare_groups_methods_and_pairs_seeds(runs, tmp_path, capsys):
    _, _, run_dirs = runs
    assert main(["compare", *map(str, run_dirs), "--json", "--pairs", "300", "--plots", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    cells = {(g["dataset"], g["method"]): g for g in out["groups"]}
    assert set(cells) == {("synthetic/mistake", "none"), ("synthetic/mistake", "beta=8")}
    assert all(g["n_runs"] == 2 for g in out["groups"])
    s = cells[("synthetic/mistake", "none")]["metrics"]["spearman_episode"]
    assert s["n"] == 2 and s["ci_low"] <= s["mean"] <= s["ci_high"]
    (paired,) = out["paired"]
    assert paired["method"] == "beta=8" and paired["n_pairs"] == 2
    assert (tmp_path / "compare_spearman_episode.png").exists()


@pytest.mark.slow  # plots every metric: several seconds
def test_compare_reads_result_lines(runs, tmp_path, capsys):
    _, data, run_dirs = runs
    lines = []
    for run in run_dirs:
        assert main([str(run), "--dataset", str(data), "--json", "--pairs", "200"]) == 0
        lines.append(json.dumps(json.loads(capsys.readouterr().out)))
    (tmp_path / "r.jsonl").write_text("\n".join(lines) + "\n")
    assert main(["compare", "--results", str(tmp_path / "r.jsonl")]) == 0
    assert "paired differences" in capsys.readouterr().out


def test_bad_input_is_a_clear_error(runs, tmp_path, capsys):
    root, data, run_dirs = runs
    assert main([str(tmp_path / "nope"), "--dataset", str(data)]) == 2
    assert "no such run folder" in capsys.readouterr().err
    other = _dataset(tmp_path / "other.h5", obs_dim=5)
    assert main([str(run_dirs[0]), "--dataset", str(other)]) == 2
    assert "different environments" in capsys.readouterr().err
    no_heldout = _dataset(tmp_path / "noheld.h5", heldout=0)
    assert main([str(run_dirs[0]), "--dataset", str(no_heldout)]) == 2
    assert "held-out" in capsys.readouterr().err
    assert main(["compare"]) == 2
    assert "give run folders" in capsys.readouterr().err
    moved = tmp_path / "moved-run"
    shutil.copytree(run_dirs[0], moved)
    info = json.loads((moved / "config.json").read_text())
    info["dataset"]["path"] = str(tmp_path / "gone.h5")
    (moved / "config.json").write_text(json.dumps(info))
    assert main(["compare", str(moved)]) == 2
    assert "not there to evaluate on" in capsys.readouterr().err
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    assert main(["compare", "--results", str(tmp_path / "bad.jsonl")]) == 2
    assert "not a JSON line" in capsys.readouterr().err
