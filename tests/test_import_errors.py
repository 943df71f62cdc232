"""Bad input to import, export and load: a clear error naming the file, exit 2, nothing written."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import prefdata
from prefdata.cli import main
from prefdata.common.errors import PrefDataError
from tests.import_builders import d4rl_arrays, dump, write_d4rl, write_pt, write_unirlhf


@pytest.fixture
def d4rl(tmp_path):
    return write_d4rl(tmp_path / "d.hdf5", d4rl_arrays([50, 50, 50], [False, True, False]))


def _fails(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    for needle in needles:
        assert needle in err, err
    return err


def test_indices_past_the_dataset(tmp_path, d4rl, capsys):
    # The view has 150 - 1 - 1 = 148 steps: the last step and the timeout at step 49 are dropped.
    folder = write_pt(tmp_path / "pt", [0, 140], [10, 20], [0, 1])
    out = tmp_path / "o.h5"
    _fails(capsys, ["import", "pt", str(folder), str(d4rl), "--out", str(out), "--query-length", "9"],
           "indices_num2", "140 + query length 9 = 149", "148 steps")
    assert not out.exists()
    assert main(["import", "pt", str(folder), str(d4rl), "--out", str(out), "--query-length", "8"]) == 0


def test_label_and_index_lengths_disagree(tmp_path, d4rl, capsys):
    folder = write_pt(tmp_path / "pt", [0, 10], [20, 30], [0, 1, 1])
    _fails(capsys, ["import", "pt", str(folder), str(d4rl), "--out", str(tmp_path / "o.h5")],
           "label_human has 3 labels", "only 2 indices")
    u = write_unirlhf(tmp_path / "u", "human_label", [0, 10, 5], [20, 30, 7], [0, 1], 5, "cc")
    _fails(capsys, ["import", "uni-rlhf", str(u), str(d4rl), "--out", str(tmp_path / "o.h5")],
           "human_label_domain", "2 labels but 3 and 3 start indices")
    assert not (tmp_path / "o.h5").exists()


def test_wrong_query_length_and_bad_labels(tmp_path, d4rl, capsys):
    u = write_unirlhf(tmp_path / "u", "human_label", [0, 10], [20, 30], [0, 1], 5, "dd")
    _fails(capsys, ["import", "uni-rlhf", str(u), str(d4rl), "--out", str(tmp_path / "o.h5"), "--query-length", "6"],
           "query length 6 given, but the file names say 5")
    bad = write_unirlhf(tmp_path / "b", "human_label", [0, 10], [20, 30], [0, 2], 5, "ee")
    _fails(capsys, ["import", "uni-rlhf", str(bad), str(d4rl), "--out", str(tmp_path / "o.h5")],
           "labels must be 0, 1 or -1", "human_label_domain")


def test_missing_files(tmp_path, d4rl, capsys):
    folder = write_pt(tmp_path / "pt", [0, 10], [20, 30], [0, 1])
    (folder / "indices_2_num2").unlink()
    _fails(capsys, ["import", "pt", str(folder), str(d4rl), "--out", str(tmp_path / "o.h5")],
           str(folder), "indices_2_num")
    _fails(capsys, ["import", "pt", str(tmp_path / "nope"), str(d4rl), "--out", str(tmp_path / "o.h5")],
           "nope: no such file")
    _fails(capsys, ["import", "pt", str(folder), "--out", str(tmp_path / "o.h5")], "exactly one D4RL")
    u = tmp_path / "u"
    write_unirlhf(u, "human_label", [0], [20], [0], 5, "ff")
    next(u.glob("indices_1_*")).unlink()
    _fails(capsys, ["import", "uni-rlhf", str(u), str(d4rl), "--out", str(tmp_path / "o.h5")], "indices_1_domain")
    _fails(capsys, ["import", "ipl", str(tmp_path / "x.npz"), "--out", str(tmp_path / "o.h5")], "x.npz: no such file")
    _fails(capsys, ["import", "minari", "ns/absent-v0", "--out", str(tmp_path / "o.h5")], "ns/absent-v0")
    assert not (tmp_path / "o.h5").exists()


def test_not_a_d4rl_or_prefdata_file(tmp_path, capsys):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(PrefDataError, match="other.h5: not a prefdata dataset"):
        prefdata.load(other)
    _fails(capsys, ["export", str(other), "--format", "ipl", str(tmp_path / "o.npz")], "other.h5",
           "not a prefdata dataset")
    _fails(capsys, ["import", "d4rl", str(other), "--out", str(tmp_path / "o.h5")], "other.h5",
           "not a D4RL-format file")
    folder = write_pt(tmp_path / "pt", [0], [20], [0])
    with pytest.raises(PrefDataError, match="need their D4RL dataset"):
        prefdata.load(folder / "label_human")
    not_npz = tmp_path / "bad.npz"
    dump([1, 2], not_npz)
    _fails(capsys, ["import", "ipl", str(not_npz), "--out", str(tmp_path / "o.h5")], "bad.npz")
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "o.npz").exists()


def test_existing_output_needs_force(tmp_path, d4rl, capsys):
    out = tmp_path / "o.h5"
    out.write_bytes(b"keep me")
    _fails(capsys, ["import", "d4rl", str(d4rl), "--out", str(out)], "already exists", "--force")
    assert out.read_bytes() == b"keep me"
    assert main(["import", "d4rl", str(d4rl), "--out", str(out), "--force", "--json"]) == 0
    with prefdata.load(out) as ds:
        # round(0.1 * 3) = 0 held-out episodes: the group is left out.
        assert ds.pool.n_episodes == 3 and not ds.has_heldout


def test_generate_needs_exactly_one_of_env_and_source(tmp_path, d4rl, capsys):
    with pytest.raises(SystemExit):
        main(["generate", "--env", "synthetic", "--source", f"d4rl:{d4rl}", "--out", str(tmp_path / "g.h5")])
    with pytest.raises(SystemExit):
        main(["generate", "--out", str(tmp_path / "g.h5")])
    capsys.readouterr()
    _fails(capsys, ["generate", "--source", "d4rl:", "--out", str(tmp_path / "g.h5")], "give a dataset")
    assert main(["generate", "--source", f"d4rl:{d4rl}", "--n", "10", "--segment-length", "5", "--episodes", "2",
                 "--heldout", "0", "--out", str(tmp_path / "g.h5"), "--json"]) == 0
    capsys.readouterr()
