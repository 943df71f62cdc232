"""Files the toolkit wrote and reads back, damaged or edited, through the console scripts: dataset
attributes, a reward run's config.json, summary.json and weights, results logs and grid files.
Each is refused with exit 2, one stderr line naming the file, the field and what was expected, no
traceback, and nothing created or changed (the snapshot of ``test_bad_inputs``)."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import WITHOUT_TORCH, make_dataset
from test_bad_inputs import ROOT, command, refused, snapshot

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "osmesa", "OMP_NUM_THREADS": "1"}


def refused_argv(work, argv, code=2) -> str:
    """``refused`` for a command line given whole (a module run with ``python -m``, or validate's
    exit 1): the return code, one line (for 2), no traceback, nothing changed."""
    before = snapshot(work)
    proc = subprocess.run(argv, cwd=work, check=False, capture_output=True, text=True, env=ENV, timeout=300)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert code != 2 or len(lines) == 1, proc.stderr
    assert snapshot(work) == before, "the refused command created or changed files"
    return proc.stderr

CONFIG = {"config": {"hidden": 8}, "mixup": {"spec": "none"},
          "model": {"in_dim": 4, "hidden": 8, "layers": 2, "members": 2}, "dataset": {"obs_dim": 3, "act_dim": 1}}


def _attrs(folder, name, **attrs):
    shutil.copyfile(folder / "d.h5", folder / name)
    with h5py.File(folder / name, "r+") as f:
        for key, value in attrs.items():
            f.attrs[key] = value


def _reward_run(folder, name, config, weights_shapes=None, summary='{"done": true}\n'):
    from safetensors.numpy import save_file

    from prefdata.common.runfolder import RunFolder

    run = folder / name
    RunFolder(run, "reward-train", ("config.json", "metrics.jsonl", "checkpoint.safetensors",
                                    "weights.safetensors")).create("not finished")
    (run / "INCOMPLETE").unlink()
    (run / "config.json").write_text(json.dumps(config) + "\n")
    (run / "summary.json").write_text(summary)
    sizes = [4, 8, 8, 1]
    shapes = weights_shapes or {**{f"weights.{i}": (2, a, b) for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))},
                                **{f"biases.{i}": (2, 1, b) for i, b in enumerate(sizes[1:])}}
    save_file({k: np.zeros(s, np.float32) for k, s in shapes.items()}, str(run / "weights.safetensors"))


def _log(folder, name, lines):
    (folder / name).write_text("".join((line if isinstance(line, str) else json.dumps(line)) + "\n" for line in lines))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    folder = tmp_path_factory.mktemp("readers")
    make_dataset(folder / "d.h5", n=40, heldout=2, episodes=3)
    with h5py.File(folder / "d.h5", "r") as f:
        obs_dim = int(f.attrs["obs_dim"])
        act_dim = int(f.attrs["act_dim"])
    _attrs(folder, "seg0.h5", segment_length=0)
    _attrs(folder, "segneg.h5", segment_length=-4)
    _attrs(folder, "ep0.h5", episode_length=0)
    _attrs(folder, "ann_text.h5", annotators="alice and bob")
    _attrs(folder, "ann_dict.h5", annotators=json.dumps({f"a{k}": k for k in range(10)}))
    _attrs(folder, "mean_nan.h5", mean_return=math.nan)
    _attrs(folder, "n_pairs.h5", n_pairs=5)
    shutil.copyfile(folder / "d.h5", folder / "int_obs.h5")
    with h5py.File(folder / "int_obs.h5", "r+") as f:
        obs = f["pool/obs"][()]
        del f["pool/obs"]
        f["pool/obs"] = obs.astype(np.int32)

    config = {**CONFIG, "model": {**CONFIG["model"], "in_dim": obs_dim + act_dim},
              "dataset": {"obs_dim": obs_dim, "act_dim": act_dim}}
    _reward_run(folder, "no-model", {k: v for k, v in config.items() if k != "model"})
    _reward_run(folder, "hidden-abc", {**config, "model": {**config["model"], "hidden": "abc"}})
    _reward_run(folder, "config-list", [1, 2, 3])
    _reward_run(folder, "huge", {**config, "model": {**config["model"], "hidden": 60000, "layers": 64, "members": 1024}})
    _reward_run(folder, "in-dim", {**config, "model": {**config["model"], "in_dim": 99}})
    _reward_run(folder, "summary-list", config, summary="[]\n")
    small = {**config, "model": {**config["model"], "in_dim": 4}, "dataset": {"obs_dim": 3, "act_dim": 1}}
    _reward_run(folder, "dump", small, weights_shapes={"weights.0": (2, 4, 8), "weights.1": (2, 8, 3),
                                                       "weights.2": (2, 8, 1), "biases.0": (2, 1, 8),
                                                       "biases.1": (2, 1, 8), "biases.2": (2, 1, 1)})

    done = {"cell": "c0", "status": "done", "axes": {"teacher": "oracle", "learner": "pebble", "seed": 0},
            "dataset": {"name": "walker"}, "metrics": {"spearman_episode": 0.5}}
    _log(folder, "not_json.jsonl", ["{not json"])
    _log(folder, "list.jsonl", [[1, 2]])
    _log(folder, "no_axes.jsonl", [{k: v for k, v in done.items() if k != "axes"}])
    _log(folder, "str_metric.jsonl", [{**done, "metrics": {"spearman_episode": "0.5"}}])
    _log(folder, "str_seed.jsonl", [{**done, "axes": {**done["axes"], "seed": "0"}}])
    result = {"method": "none", "env": "synthetic", "teacher": "oracle", "seed": 0, "spearman_episode": 0.5}
    _log(folder, "cmp_list.jsonl", [[result]])
    _log(folder, "cmp_str_metric.jsonl", [{**result, "spearman_episode": "high"}])
    _log(folder, "cmp_str_seed.jsonl", [{**result, "seed": "zero"}])
    from import_builders import d4rl_arrays, write_d4rl

    write_d4rl(folder / "offline.hdf5", d4rl_arrays([30, 40, 35, 20], [True, False, False, True]))
    (folder / "grid-folder").mkdir()
    (folder / "folder").mkdir()
    return folder


PREFDATA = [
    (("info", "seg0.h5"), "attribute segment_length is 0, expected a whole number >= 1"),
    (("info", "segneg.h5"), "attribute segment_length is -4"),
    (("validate", "seg0.h5"), "attribute segment_length is 0"),
    (("info", "ep0.h5"), "attribute episode_length is 0"),
    (("info", "ann_text.h5"), "attribute annotators is str 'alice and bob', expected a JSON list"),
    (("info", "ann_dict.h5"), "attribute annotators is dict"),
    (("relabel", "mean_nan.h5", "--teacher", "equal", "--out", "x.h5"), "attribute mean_return is nan"),
    (("info", "n_pairs.h5"), f"attribute n_pairs is 5, but /pairs/seg has {40} rows"),
    (("info", "int_obs.h5"), "/pool (the pool): obs should be float32, is int32"),
    (("import", "d4rl", "offline.hdf5", "--query-length", "1000", "--out", "x.h5"),
     "--query-length 1000 is longer than the longest pool episode of offline.hdf5"),
]


@pytest.mark.parametrize("argv,needle", PREFDATA, ids=[" ".join(a) for a, _ in PREFDATA])
def test_dataset_attributes(work, argv, needle):
    assert needle in refused_argv(work, command("prefdata") + list(argv), code=1 if argv[0] == "validate" else 2)


REPORT = [
    ("not_json.jsonl", "not_json.jsonl:1: not a JSON line"),
    ("list.jsonl", "list.jsonl:1: the top level is [1, 2], expected an object"),
    ("no_axes.jsonl", "no_axes.jsonl (record 1): no field axes"),
    ("str_metric.jsonl", "str_metric.jsonl (record 1): metrics.spearman_episode is \"0.5\", expected a number"),
    ("str_seed.jsonl", "str_seed.jsonl (record 1): axes.seed is \"0\", expected a whole number"),
    ("folder", "folder is a directory"),
]


@pytest.mark.parametrize("log,needle", REPORT, ids=[log for log, _ in REPORT])
def test_robustness_report_reads_logs_with_care(work, log, needle):
    assert needle in refused_argv(work, [sys.executable, "-m", "bench.reports.robustness", log, "--out", "r.md",
                                         "--figures", "figs"])


# Each is refused before PyTorch is imported (well under a second a command; compare's about 2 s, SciPy).
TRAINERS = [
    ("reward-eval", ("no-model", "--dataset", "d.h5"), "no-model/config.json: no field model"),
    ("reward-eval", ("hidden-abc", "--dataset", "d.h5"), "config.json: model.hidden is \"abc\", expected a whole number"),
    ("reward-eval", ("config-list", "--dataset", "d.h5"), "config.json: the top level is [1, 2, 3], expected an object"),
    ("reward-eval", ("huge", "--dataset", "d.h5"), "the reward model of huge/config.json needs at least"),
    ("reward-eval", ("in-dim", "--dataset", "d.h5"), "model.in_dim is 99, expected dataset.obs_dim + dataset.act_dim"),
    ("reward-eval", ("summary-list", "--dataset", "d.h5"), "summary.json: the top level is [], expected an object"),
    ("reward-eval", ("dump", "--dataset", "d.h5"), "tensor 'weights.1' has shape [2, 8, 3]"),
    ("reward-eval", ("compare", "--results", "cmp_list.jsonl"), "expected an object"),
    ("reward-eval", ("compare", "--results", "cmp_str_metric.jsonl"), "spearman_episode is \"high\", expected a number"),
    ("reward-eval", ("compare", "--results", "cmp_str_seed.jsonl"), "seed is \"zero\", expected a whole number"),
    ("reward-sweep", ("grid-folder",), "grid file grid-folder is a directory"),
    ("reward-sweep", ("d.h5",), "grid file d.h5 is not text"),
    ("reward-train", ("int_obs.h5", "--out", "run"), "obs should be float32, is int32"),
]


def _id(case) -> str:
    script, argv, _ = case.values if hasattr(case, "values") else case
    return f"{script} {' '.join(argv)}"


@pytest.mark.parametrize("script,argv,needle", TRAINERS, ids=[_id(t) for t in TRAINERS])
def test_trainers_read_back_with_care(work, script, argv, needle):
    assert needle in refused(work, script, *argv)


@pytest.mark.parametrize("run, needle", [
    ("dump", "tensor 'weights.1' has shape [2, 8, 3]"),
    ("summary-list", "summary.json: the top level is [], expected an object"),
    ("no-such-run", "no-such-run: no such run folder"),
])
def test_reward_eval_refuses_a_bad_run_before_importing_pytorch(work, run, needle):
    """The run folder is checked as ``reward_learning.load`` checks it, before PyTorch is imported."""
    before = snapshot(work)
    proc = subprocess.run([sys.executable, "-c", WITHOUT_TORCH.format(module="eval.cli", argv=[run, "--dataset", "d.h5"])],
                          cwd=work, capture_output=True, text=True, env=ENV, timeout=300)
    assert proc.stdout.split() == ["2", "False"], proc.stdout + proc.stderr  # exit 2, PyTorch never imported
    assert needle in proc.stderr and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert snapshot(work) == before


def test_a_one_cell_log_writes_tables_of_even_width(work):
    """A results log of one finished cell (PEBBLE alone) gives a report whose every markdown table
    has as many columns in its header as in its separator and its rows."""
    done = {"cell": "c0", "status": "done", "axes": {"teacher": "mistake,eps=0.2", "learner": "pebble", "seed": 0},
            "dataset": {"name": "walker", "pool": {"env": "walker", "n": 100}}, "wall_s": 3.0,
            "metrics": {"spearman_episode": 0.5, "accuracy_oracle": 0.7, "ece": 0.1, "memorized_frac": 0.6}}
    (work / "one-cell").mkdir()
    try:
        _log(work / "one-cell", "results.jsonl", [done])
        proc = subprocess.run([sys.executable, "-m", "bench.reports.robustness", "one-cell/results.jsonl",
                               "--out", "one-cell/r.md", "--figures", "one-cell/figs"], cwd=work, capture_output=True,
                              text=True, env=ENV, timeout=300)
        assert proc.returncode == 0, proc.stderr
        table: list[int] = []
        for line in (work / "one-cell" / "r.md").read_text().splitlines() + [""]:
            if line.startswith("|"):
                table.append(line.strip().strip("|").count("|") + 1)
            elif table:
                assert len(set(table)) == 1 and len(table) >= 2, (table, line)
                table = []
    finally:
        shutil.rmtree(work / "one-cell")
