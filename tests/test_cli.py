"""The prefdata command line: generate, info, validate, relabel, and its errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

import prefdata
from prefdata.cli import main

GEN = ["generate", "--env", "synthetic", "--n", "150", "--episodes", "5", "--heldout", "3"]


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_generate_info_validate(tmp_path, capsys):
    path = tmp_path / "d.h5"
    code, out, _ = run(capsys, *GEN, "--teacher", "mistake", "--out", str(path), "--json")
    assert code == 0
    info = json.loads(out)
    for key in ("n_pairs", "n_skipped", "n_equal", "n_corrupted", "segment_length", "obs_dim", "act_dim",
                "env", "teacher", "schema_version"):
        assert key in info
    assert info["n_pairs"] == 150 and info["teacher"] == "mistake" and info["segment_length"] == 25
    assert 0 < info["n_corrupted"] < 40
    code, out, _ = run(capsys, "info", str(path), "--json")
    assert json.loads(out)["n_pairs"] == 150
    code, out, _ = run(capsys, "validate", str(path))
    assert code == 0 and "valid" in out
    with prefdata.load(path) as ds:
        assert "generate --env synthetic" in ds.attrs["command"]


@pytest.mark.parametrize("teacher", ["oracle", "mistake", "equal", "skip", "myopic", "stochastic",
                                     "beta=1,gamma=0.9,eps_mistake=0.2"])
def test_every_teacher_from_the_cli(tmp_path, capsys, teacher):
    code, out, _ = run(capsys, *GEN, "--teacher", teacher, "--out", str(tmp_path / "d.h5"), "--json")
    assert code == 0
    info = json.loads(out)
    assert info["n_pairs"] + info["n_skipped"] == 150


def test_crowd_from_the_cli(tmp_path, capsys):
    path = tmp_path / "crowd.h5"
    code, out, _ = run(capsys, *GEN, "--annotator", "alice:oracle", "--annotator", "bob:mistake,eps_mistake=0.5",
                       "--crowd", "all", "--out", str(path), "--json")
    assert code == 0 and json.loads(out)["n_pairs"] == 300
    with prefdata.load(path) as ds:
        assert [a["name"] for a in ds.attrs["annotators"]] == ["alice", "bob"]
        a = ds.pair_arrays()
        assert not a["corrupted"][a["annotator"] == 0].any()
        assert a["corrupted"][a["annotator"] == 1].mean() > 0.3


def test_relabel_keeps_segments(tmp_path, capsys):
    src, out = tmp_path / "src.h5", tmp_path / "eq.h5"
    run(capsys, *GEN, "--teacher", "oracle", "--out", str(src))
    code, text, _ = run(capsys, "relabel", str(src), "--teacher", "equal", "--out", str(out), "--json")
    assert code == 0 and json.loads(text)["n_equal"] > 0
    with prefdata.load(src) as a, prefdata.load(out) as b:
        np.testing.assert_array_equal(a.pair_arrays()["obs"], b.pair_arrays()["obs"])
        assert b.attrs["teacher"] == "equal" and b.attrs["relabelled_from_teacher"] == "oracle"
        # equal overrides only near-ties; every other label is the oracle's
        lab = b.table.label
        not_equal = lab[:, 1] != 0.5
        np.testing.assert_array_equal(lab[not_equal], a.table.label[not_equal])


def test_relabel_recovers_skipped_queries(tmp_path, capsys):
    src, out = tmp_path / "skip.h5", tmp_path / "oracle.h5"
    run(capsys, *GEN, "--teacher", "skip,eps_skip=1", "--out", str(src))
    with prefdata.load(src) as ds:
        assert ds.attrs["n_skipped"] > 0
    run(capsys, "relabel", str(src), "--teacher", "oracle", "--out", str(out))
    with prefdata.load(out) as ds:
        assert len(ds) == 150 and ds.attrs["n_skipped"] == 0


@pytest.mark.parametrize("argv, needle", [
    (["generate", "--env", "moon", "--n", "5"], "unknown env"),
    (["generate", "--env", "synthetic", "--teacher", "grumpy"], "unknown teacher"),
    (["generate", "--env", "synthetic", "--teacher", "eps_mistake=1.2"], "eps_mistake"),
    (["generate", "--env", "synthetic", "--teacher", "gamma=0"], "gamma"),
    (["generate", "--env", "synthetic", "--segment-length", "500", "--episodes", "1", "--heldout", "0"], "longer"),
    (["info", "/does/not/exist.h5"], "no such file"),
])
def test_bad_input_is_a_clear_error(tmp_path, capsys, argv, needle):
    code, out, err = run(capsys, *argv, *(["--out", str(tmp_path / "o.h5")] if argv[0] == "generate" else []))
    assert code == 2 and needle in err and "Traceback" not in err
    assert not (tmp_path / "o.h5").exists()


def test_n_below_one_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        main(["generate", "--env", "synthetic", "--n", "0"])
    assert e.value.code == 2
    assert "must be >= 1" in capsys.readouterr().err


def test_no_overwrite_without_force(tmp_path, capsys):
    path = tmp_path / "d.h5"
    run(capsys, *GEN, "--out", str(path))
    before = path.read_bytes()
    code, _, err = run(capsys, *GEN, "--seed", "5", "--out", str(path))
    assert code == 2 and "--force" in err and path.read_bytes() == before
    code, _, _ = run(capsys, *GEN, "--seed", "5", "--out", str(path), "--force")
    assert code == 0 and path.read_bytes() != before


def test_validate_exit_code_on_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    code, _, err = run(capsys, "validate", str(bad))
    assert code == 1 and "problem" in err


def test_console_script_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "prefdata.cli", "info", str(tmp_path / "missing.h5")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "no such file" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "prefdata.cli", "generate", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "--teacher" in proc.stdout
