"""The restricted unpickler, imitation pickles and IPL npz files."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import prefdata
from prefdata.common.errors import PrefDataError
from prefdata.importers import ImportConfig, detect, import_dataset
from prefdata.importers.safe_pickle import safe_load, safe_loads
from tests.import_builders import CommandPayload, d4rl_arrays, dump, write_d4rl, write_imitation, write_ipl, write_pt


def test_numpy_arrays_of_numpy_1_and_2_round_trip():
    a = np.arange(12, dtype=np.int32).reshape(3, 4)
    objects = {"a": a, "f": np.float64(2.5), "list": [1, -1, 0], "obj": np.array([{"x": 1}], dtype=object)}
    back = safe_loads(pickle.dumps(objects, protocol=4))
    np.testing.assert_array_equal(back["a"], a)
    assert back["f"] == 2.5 and back["list"] == [1, -1, 0] and back["obj"][0] == {"x": 1}
    # numpy 1.x writes numpy.core.multiarray; numpy 2 writes numpy._core.multiarray.
    old = pickle.dumps(a, protocol=2).replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    assert b"numpy.core.multiarray" in old
    np.testing.assert_array_equal(safe_loads(old), a)


@pytest.mark.parametrize("protocol", [0, 2, 4, 5])
def test_a_pickle_that_would_run_a_command_is_refused(tmp_path, protocol):
    marker = tmp_path / "marker"
    payload = pickle.dumps({"labels": [CommandPayload(f"touch {marker}")]}, protocol=protocol)
    with pytest.raises(PrefDataError, match="refused to unpickle.*system"):
        safe_loads(payload, "evil.pkl")
    assert not marker.exists()
    # The same bytes do run the command with the standard unpickler: the test is meaningful.
    pickle.loads(payload)
    assert marker.exists()


def test_a_malicious_label_file_is_refused_by_the_importer(tmp_path):
    marker = tmp_path / "marker"
    folder = write_pt(tmp_path / "pt", [0, 10], [20, 30], [0, 1])
    dump(CommandPayload(f"touch {marker}"), folder / "label_human")
    data = write_d4rl(tmp_path / "d.hdf5", d4rl_arrays([60, 60], [False, False]))
    with pytest.raises(PrefDataError, match="label_human: refused to unpickle"):
        import_dataset("pt", [str(folder), str(data)], tmp_path / "out.h5", ImportConfig(query_length=5))
    assert not marker.exists()
    assert not (tmp_path / "out.h5").exists()


@pytest.mark.parametrize("name", ["builtins.eval", "subprocess.Popen", "numpy.load", "numpy.lib.npyio.load"])
def test_other_globals_are_refused(name):
    module, attr = name.rsplit(".", 1)
    data = b"\x80\x02c" + module.encode() + b"\n" + attr.encode() + b"\nq\x00."
    with pytest.raises(PrefDataError, match=f"{module}.{attr}"):
        safe_loads(data)


def test_garbage_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(b"\x80\x04not really")
    with pytest.raises(PrefDataError, match="bad.pkl"):
        safe_load(bad)
    with pytest.raises(PrefDataError, match="no such file"):
        safe_load(tmp_path / "missing.pkl")


def test_imitation_pickle_flips_direction_and_drops_final_obs(tmp_path):
    path = tmp_path / "prefs.pkl"
    raw = write_imitation(path, n=6, T=8)
    assert detect(path) == "imitation"
    with prefdata.load(path) as ds:
        p = ds.pair_arrays()
        np.testing.assert_array_equal(p["label"][:, 1], (1 - raw["preferences"]).astype(np.float32))
        np.testing.assert_array_equal(p["obs"], raw["obs"][:, :, :8].astype(np.float32))
        np.testing.assert_array_equal(p["act"], raw["acts"])
        np.testing.assert_array_equal(p["reward"], raw["rews"].astype(np.float32))
        R = raw["rews"].astype(np.float32).astype(np.float64).sum(axis=2)
        second_better = R[:, 0] < R[:, 1]
        np.testing.assert_array_equal(p["oracle_label"][:, 1], second_better)
        decided = raw["preferences"] != 0.5
        np.testing.assert_array_equal(p["corrupted"], decided & ((raw["preferences"] < 0.5) != second_better))
        assert ds.segment_length == 8 and not ds.has_heldout
        tmp = ds.path
        assert tmp.exists()
    assert not tmp.exists()


def test_ipl_files_concatenate_as_annotators(tmp_path):
    a = write_ipl(tmp_path / "num4_q5_human_train.npz", 4, 5)
    b = write_ipl(tmp_path / "num3_q5_script_eval.npz", 3, 5, seed=1)
    out = import_dataset("ipl", [str(tmp_path / "num4_q5_human_train.npz"), str(tmp_path / "num3_q5_script_eval.npz")],
                         tmp_path / "ipl.h5")
    with prefdata.load(out) as ds:
        p = ds.pair_arrays()
        np.testing.assert_array_equal(p["annotator"], [0] * 4 + [1] * 3)
        np.testing.assert_array_equal(p["label"][:, 1], np.concatenate([a["label"], b["label"]]).astype(np.float32))
        np.testing.assert_array_equal(p["obs"][4:, 1], b["obs_2"].astype(np.float32))
        assert [x["params"]["kind"] for x in ds.attrs["annotators"]] == ["human", "script"]


def test_ipl_wrong_query_length_in_name(tmp_path):
    write_ipl(tmp_path / "num4_q9_human_train.npz", 4, 5)
    with pytest.raises(PrefDataError, match="query length 9.*5 steps"):
        import_dataset("ipl", [str(tmp_path / "num4_q9_human_train.npz")], tmp_path / "x.h5")


def test_codecs_encode_only_for_latin1_bytes():
    data = b"\x80\x02c_codecs\nencode\nX\x03\x00\x00\x00abcX\x06\x00\x00\x00base64\x86R."
    with pytest.raises(PrefDataError, match="only allowed for latin1"):
        safe_loads(data)
