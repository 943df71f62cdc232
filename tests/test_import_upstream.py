"""The real label files of Uni-RLHF, Preference Transformer and IPL (tests/fixtures/upstream)."""

from __future__ import annotations

import pickle
import pickletools

import numpy as np
import pytest

import prefdata
from prefdata.importers import ImportConfig, import_dataset
from tests.import_builders import d4rl_arrays, upstream_fixtures, write_d4rl


def trusted_pickle(path):
    """The fixture files are plain data; check that before using the standard unpickler as an
    independent reference (only numpy's reconstruction globals may appear)."""
    data = path.read_bytes()
    strings = [arg for op, arg, _ in pickletools.genops(data) if op.name == "SHORT_BINUNICODE"]
    assert set(strings) <= {"numpy.core.multiarray", "_reconstruct", "numpy", "ndarray", "dtype",
                            "i4", "i8", "f8", "<", "|"}, strings
    return pickle.loads(data)


@pytest.fixture(scope="module")
def big_d4rl(tmp_path_factory):
    """A D4RL file long enough for every fixture index (max 1995123 + 100 < 2.1M steps): 1000-step
    episodes ending in timeouts, every seventh in a terminal instead."""
    up = upstream_fixtures()
    need = max(int(np.max(trusted_pickle(p))) for p in up.rglob("indices*")) + 200
    n_episodes = need // 1000 + 2
    arrays = d4rl_arrays([1000] * n_episodes, [e % 7 == 3 for e in range(n_episodes)], obs_dim=2, act_dim=1)
    path = write_d4rl(tmp_path_factory.mktemp("d4rl") / "big.hdf5", arrays)
    view = np.array([i for i in range(len(arrays["rewards"]) - 1) if not arrays["timeouts"][i]])
    return path, arrays, view


def _counts(values):
    values = np.asarray(values)
    return {v: int(np.sum(values == v)) for v in (0, 1, -1)}


@pytest.mark.parametrize("env, n_labels", [("walker2d-medium-expert-v2", 100), ("hopper-medium-replay-v2", 500)])
def test_pt_fixture(tmp_path, big_d4rl, env, n_labels):
    path, arrays, view = big_d4rl
    folder = upstream_fixtures() / "preference-transformer" / env
    labels = trusted_pickle(folder / "label_human")
    idx1 = trusted_pickle(next(folder.glob("indices_num*")))
    idx2 = trusted_pickle(next(folder.glob("indices_2_*")))
    assert len(labels) == n_labels
    out = import_dataset("pt", [str(folder), str(path)], tmp_path / "pt.h5")
    with prefdata.load(out) as ds:
        assert len(ds) == n_labels
        assert ds.segment_length == 100
        y = ds.table.label[:, 1]
        c = _counts(labels)
        assert (int(np.sum(y == 0)), int(np.sum(y == 1)), int(np.sum(y == 0.5))) == (c[0], c[1], c[-1])
        # The LAST len(labels) indices; segment steps are read off observations[:, 0] (the raw index).
        sample = np.linspace(0, n_labels - 1, 7).astype(int)
        p = ds.pair_arrays(sample)
        for row, k in enumerate(sample):
            a, b = idx1[len(idx1) - n_labels + k], idx2[len(idx2) - n_labels + k]
            np.testing.assert_array_equal(p["obs"][row, 0, :, 0], view[a:a + 100])
            np.testing.assert_array_equal(p["obs"][row, 1, :, 0], view[b:b + 100])
            np.testing.assert_array_equal(p["reward"][row, 1], arrays["rewards"][view[b:b + 100]])


def test_unirlhf_fixture(tmp_path, big_d4rl):
    path, arrays, view = big_d4rl
    folder = upstream_fixtures() / "uni-rlhf"
    human = trusted_pickle(next(folder.glob("human_label_*")))
    fake = trusted_pickle(next(folder.glob("fake_label_*")))
    out = import_dataset("uni-rlhf", [str(folder), str(path)], tmp_path / "u.h5", ImportConfig(heldout_fraction=0.05))
    with prefdata.load(out) as ds:
        assert ds.segment_length == 200
        kinds = [a["params"]["kind"] for a in ds.attrs["annotators"]]
        t = ds.table
        h = t.label[t.annotator == kinds.index("human")]
        c = _counts(human)
        assert len(h) == len(human) == 2000
        assert (int(np.sum(h[:, 1] == 0)), int(np.sum(h[:, 1] == 1)), int(np.sum(h[:, 1] == 0.5))) == (c[0], c[1], c[-1])
        s = t.label[t.annotator == kinds.index("scripted")]
        np.testing.assert_array_equal(s, fake.astype(np.float32))
        idx1 = trusted_pickle(next(folder.glob("indices_1_*816cc*")))
        first = np.flatnonzero(t.annotator == kinds.index("human"))[[0, 500, 1999]]
        p = ds.pair_arrays(first)
        for row, k in enumerate([0, 500, 1999]):
            np.testing.assert_array_equal(p["obs"][row, 0, :, 0], view[idx1[k]:idx1[k] + 200])
        # Held-out episodes: none of their steps is in any segment.
        steps = ds.pair_arrays()["obs"][..., 0].astype(np.int64).ravel()
        assert ds.has_heldout
        assert not np.isin(ds.heldout.obs[:, 0].astype(np.int64), steps).any()


def test_ipl_fixture():
    path = upstream_fixtures() / "ipl" / "hme_human_eval.npz"
    raw = np.load(path)
    with prefdata.load(path) as ds:
        assert len(ds) == len(raw["label"]) == 10
        p = ds.pair_arrays()
        np.testing.assert_array_equal(p["label"][:, 1], raw["label"].astype(np.float32))
        np.testing.assert_array_equal(p["obs"][:, 0], raw["obs_1"].astype(np.float32))
        np.testing.assert_array_equal(p["act"][:, 1], raw["action_2"].astype(np.float32))
        assert ds.attrs["has_true_reward"] is False
        assert not ds.has_heldout
