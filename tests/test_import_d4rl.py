"""D4RL files, and the PT / Uni-RLHF label files that index into their qlearning_dataset view."""

from __future__ import annotations

import numpy as np
import pytest

import prefdata
from prefdata.common.errors import PrefDataError
from prefdata.format import file_hash
from prefdata.importers import ImportConfig, import_dataset
from prefdata.importers.cli import annotator_agreement
from prefdata.importers.d4rl import qlearning_indices, read_d4rl
from tests.import_builders import d4rl_arrays, reference_qlearning, write_d4rl, write_pt, write_unirlhf

LENGTHS = [30, 45, 12, 60, 25, 40, 33, 50]
TERMINAL = [False, True, False, False, True, False, True, False]


@pytest.fixture
def small(tmp_path):
    arrays = d4rl_arrays(LENGTHS, TERMINAL)
    return arrays, write_d4rl(tmp_path / "small.hdf5", arrays)


def test_episodes_split_at_terminals_and_timeouts(tmp_path, small):
    arrays, path = small
    out = import_dataset("d4rl", [str(path)], tmp_path / "d.h5", ImportConfig(heldout_fraction=0.25))
    with prefdata.load(out) as ds:
        assert len(ds) == 0
        episodes = list(ds.pool) + list(ds.heldout)
        assert ds.heldout.n_episodes == round(0.25 * len(LENGTHS))
    assert sorted(len(e.reward) for e in episodes) == sorted(LENGTHS)
    starts = np.concatenate([[0], np.cumsum(LENGTHS)[:-1]])
    for e in episodes:
        first = int(e.obs[0, 0])
        k = list(starts).index(first)
        steps = np.arange(first, first + LENGTHS[k])
        np.testing.assert_array_equal(e.obs, arrays["observations"][steps])
        np.testing.assert_array_equal(e.act, arrays["actions"][steps])
        np.testing.assert_array_equal(e.reward, arrays["rewards"][steps])


def test_column_rewards_and_terminals_read_like_flat_ones(tmp_path):
    arrays = d4rl_arrays(LENGTHS, TERMINAL)
    flat = read_d4rl(write_d4rl(tmp_path / "a.hdf5", arrays))
    column = read_d4rl(write_d4rl(tmp_path / "b.hdf5", arrays, column_rewards=True))
    np.testing.assert_array_equal(flat.rewards, column.rewards)
    np.testing.assert_array_equal(flat.episode_offsets(), column.episode_offsets())


def test_qlearning_view_matches_d4rl_step_by_step(tmp_path, small):
    arrays, path = small
    ref = reference_qlearning(arrays)
    view = qlearning_indices(read_d4rl(path))
    np.testing.assert_array_equal(view, ref["raw"])
    assert len(view) == len(arrays["rewards"]) - 1 - int(arrays["timeouts"][:-1].sum())
    # Without timeouts d4rl counts steps instead; its counter restarts at 1 after a terminal.
    no_timeouts = read_d4rl(write_d4rl(tmp_path / "nt.hdf5", arrays, timeouts=False))
    np.testing.assert_array_equal(qlearning_indices(no_timeouts, 20), reference_qlearning(
        {k: v for k, v in arrays.items() if k != "timeouts"}, 20)["raw"])
    with pytest.raises(PrefDataError, match="--max-episode-steps"):
        qlearning_indices(no_timeouts)


def _check_pairs(ds, ref, idx1, idx2, L):
    p = ds.pair_arrays()
    for k, (a, b) in enumerate(zip(idx1, idx2)):
        np.testing.assert_array_equal(p["obs"][k, 0], ref["observations"][a:a + L])
        np.testing.assert_array_equal(p["obs"][k, 1], ref["observations"][b:b + L])
        np.testing.assert_array_equal(p["act"][k, 1], ref["actions"][b:b + L])
        np.testing.assert_array_equal(p["reward"][k, 0], ref["rewards"][a:a + L])
    return p


def test_pt_segments_are_slices_of_the_qlearning_view(tmp_path, small):
    arrays, path = small
    ref = reference_qlearning(arrays)
    L = 10
    # Starts just before and after the first timeout (raw step 29, dropped from the view), one
    # crossing the terminal at raw step 74, and ordinary ones; more indices than labels (LAST rule).
    idx1 = np.array([5, 0, 22, 25, 70, 100, 130])
    idx2 = np.array([6, 3, 29, 31, 60, 2, 150])
    labels = [1, 0, -1, 1, 0]
    folder = write_pt(tmp_path / "human_label" / "env-v2", idx1, idx2, labels)
    out = import_dataset("pt", [str(folder), str(path)], tmp_path / "pt.h5",
                         ImportConfig(query_length=L, heldout_fraction=0.0))
    with prefdata.load(out) as ds:
        p = _check_pairs(ds, ref, idx1[-5:], idx2[-5:], L)
        np.testing.assert_array_equal(p["label"][:, 1], [1, 0, 0.5, 1, 0])
        np.testing.assert_array_equal(p["label"][:, 0], [0, 1, 0.5, 0, 1])
        R = p["reward"].astype(np.float64).sum(axis=2)
        np.testing.assert_array_equal(p["oracle_label"][:, 1], (R[:, 0] < R[:, 1]).astype(np.float32))
        decided = np.array(labels) != -1
        expect = decided & ((np.array(labels) == 1) != (R[:, 0] < R[:, 1]))
        np.testing.assert_array_equal(p["corrupted"], expect)
        # view start 25 + 10 steps crosses the dropped timeout step: kept as its own episode.
        assert ds.attrs["n_crossing_segments"] >= 1
        assert ds.attrs["segment_length"] == L


def test_pt_query_length_from_file_name_and_conflicts(tmp_path, small):
    arrays, path = small
    folder = write_pt(tmp_path / "q", [0, 40], [50, 90], [0, 1], q=7)
    out = import_dataset("pt", [str(folder), str(path)], tmp_path / "q.h5")
    with prefdata.load(out) as ds:
        assert ds.segment_length == 7
    with pytest.raises(PrefDataError, match="query length 8 given, but the file names say 7"):
        import_dataset("pt", [str(folder), str(path)], tmp_path / "q2.h5", ImportConfig(query_length=8))
    assert not (tmp_path / "q2.h5").exists()


def test_unirlhf_human_and_scripted_sets(tmp_path, small):
    arrays, path = small
    ref = reference_qlearning(arrays)
    L = 12
    idx1, idx2 = np.array([0, 17, 100, 200]), np.array([40, 60, 180, 5])
    human = np.array([0, 1, -1, 1])
    fake = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0], [0.0, 1.0]])
    folder = tmp_path / "labels"
    write_unirlhf(folder, "human_label", idx1, idx2, human, L, "aaaa")
    write_unirlhf(folder, "fake_label", idx1[::-1], idx2[::-1], fake, L, "bbbb")
    out = import_dataset("uni-rlhf", [str(folder), str(path)], tmp_path / "u.h5")
    with prefdata.load(out) as ds:
        names = [a["name"] for a in ds.attrs["annotators"]]
        assert names == ["uni-rlhf-human:aaaa", "uni-rlhf-scripted:bbbb"]
        p = _check_pairs(ds, ref, np.concatenate([idx1, idx1[::-1]]), np.concatenate([idx2, idx2[::-1]]), L)
        np.testing.assert_array_equal(p["label"][:4, 1], [0, 1, 0.5, 1])
        np.testing.assert_array_equal(p["label"][4:], fake)
        np.testing.assert_array_equal(p["annotator"], [0] * 4 + [1] * 4)
        # The same queries in both sets share their segments.
        np.testing.assert_array_equal(p["seg"][:4], p["seg"][4:][::-1])
        [row] = annotator_agreement(ds)
    same_query_fake = fake[::-1, 1]
    decided = (human != -1) & (same_query_fake != 0.5)
    assert row["n_common"] == 4 and row["n_both_decided"] == decided.sum()
    assert row["n_disagree"] == np.sum((human == 1)[decided] != (same_query_fake == 1)[decided])


def test_heldout_episodes_are_untouched_by_pairs(tmp_path, small):
    arrays, path = small
    folder = write_pt(tmp_path / "h", [0, 40], [50, 90], [0, 1])
    out = import_dataset("pt", [str(folder), str(path)], tmp_path / "h.h5",
                         ImportConfig(query_length=5, heldout_fraction=0.5, seed=3))
    with prefdata.load(out) as ds:
        used = set(ds.pair_arrays()["obs"][..., 0].astype(int).ravel().tolist())
        held = set(ds.heldout.obs[:, 0].astype(int).tolist())
        assert ds.heldout.n_episodes == round(0.5 * len(LENGTHS))
        assert not used & held
        assert len(held) + ds.pool.n_steps == len(arrays["rewards"])


def test_import_is_deterministic(tmp_path, small):
    arrays, path = small
    folder = write_pt(tmp_path / "det", [0, 40, 77], [50, 90, 3], [0, 1, -1])
    a = import_dataset("pt", [str(folder), str(path)], tmp_path / "a.h5", ImportConfig(query_length=5, seed=1))
    b = import_dataset("pt", [str(folder), str(path)], tmp_path / "b.h5", ImportConfig(query_length=5, seed=1))
    assert file_hash(a) == file_hash(b)
