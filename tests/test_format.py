"""Round trip of the dataset format, determinism, validation and bad files."""

import filecmp
import shutil

import h5py
import numpy as np
import pytest

import prefdata
from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format import PairTable, PreferenceDataset, write_dataset
from prefdata.synthetic import SyntheticSource, true_reward
from prefdata.validate import validate
from tests.conftest import make_dataset


def test_pair_arrays_equal_direct_slices_of_the_pool(small_dataset):
    with prefdata.load(small_dataset) as ds:
        assert len(ds) == 200
        idx = np.array([7, 0, 199, 7])
        got = ds.pair_arrays(idx)
        H = ds.segment_length
        pool = ds.pool
        episode, start = ds.segment_index
        for row, i in enumerate(idx):
            for side in (0, 1):
                s = ds.table.seg[i, side]
                a = pool.offsets[episode[s]] + start[s]
                np.testing.assert_array_equal(got["obs"][row, side], pool.obs[a:a + H])
                np.testing.assert_array_equal(got["act"][row, side], pool.act[a:a + H])
                np.testing.assert_array_equal(got["reward"][row, side], pool.reward[a:a + H])
        assert got["obs"].shape == (4, 2, H, 8) and got["act"].shape == (4, 2, H, 2)
        assert got["reward"].shape == (4, 2, H) and got["label"].shape == (4, 2)
        assert got["corrupted"].dtype == bool
        # the stored true rewards are the synthetic task's reward of the stored states and actions
        np.testing.assert_allclose(got["reward"], true_reward(got["obs"], got["act"]), rtol=1e-6)
        # the oracle label agrees with the stored true returns
        sums = got["reward"].sum(-1)
        np.testing.assert_array_equal(got["oracle_label"][:, 1] == 1, sums[:, 0] < sums[:, 1])


def test_heldout_episodes_are_full_and_disjoint(small_dataset):
    with prefdata.load(small_dataset) as ds:
        held = list(ds.heldout_episodes())
        assert len(held) == 5 and all(len(e.reward) == 60 for e in held)
        assert not set(ds.heldout.source_seed) & set(ds.pool.source_seed)
        assert ds.attrs["n_heldout_episodes"] == 5


def test_attributes_describe_the_file(small_dataset):
    with prefdata.load(small_dataset) as ds:
        a = ds.attrs
        assert a["schema_version"] == 1 and a["format"] == "prefdata"
        assert a["teacher"] == "mistake" and a["segment_length"] == 25 and a["episode_length"] == 60
        (ann,) = a["annotators"]
        assert ann["params"]["eps_mistake"] == 0.1 and ann["params"]["beta"] == "inf"
        th = ann["thresholds"]
        assert th["mean_return"] == pytest.approx(ds.pool.returns().mean())
        assert th["margin"] == pytest.approx(th["mean_return"] * 25 / 60)
        assert set(a["seeds"]) == {"pool", "heldout", "pairs", "teacher"}


def test_same_seed_gives_byte_identical_file(tmp_path):
    path = tmp_path / "d.h5"
    make_dataset(path, seed=3)
    shutil.move(path, tmp_path / "first.h5")
    make_dataset(path, seed=3)
    assert filecmp.cmp(path, tmp_path / "first.h5", shallow=False)
    make_dataset(tmp_path / "other.h5", seed=4)
    with prefdata.load(path) as a, prefdata.load(tmp_path / "other.h5") as b:
        assert not np.array_equal(a.table.seg, b.table.seg) or not np.array_equal(a.pool.obs, b.pool.obs)


def test_generated_file_validates(small_dataset):
    assert validate(small_dataset) == []


def test_storage_is_compressed_and_chunked(small_dataset):
    with h5py.File(small_dataset) as f:
        for name in ("pool/obs", "pool/act", "pool/reward", "pairs/label"):
            assert f[name].compression == "gzip" and f[name].chunks is not None
        assert f["pool/obs"].dtype == np.float32
        assert "obs" not in f["pairs"]  # segments are referenced, never copied


def test_missing_file():
    with pytest.raises(PrefDataError, match="no such file"):
        prefdata.load("/nonexistent/x.h5")


def test_corrupt_and_truncated_files(small_dataset, tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(PrefDataError, match="not a readable HDF5"):
        prefdata.load(junk)
    truncated = tmp_path / "trunc.h5"
    truncated.write_bytes(small_dataset.read_bytes()[:2000])
    with pytest.raises(PrefDataError):
        prefdata.load(truncated).pair_arrays()
    assert validate(truncated)


def test_wrong_schema_version(small_dataset):
    with h5py.File(small_dataset, "r+") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(PrefDataError, match="schema version 99"):
        prefdata.load(small_dataset)
    assert any("schema version" in p for p in validate(small_dataset))


def test_foreign_hdf5_is_refused(tmp_path):
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["observations"] = np.zeros((3, 2))
    with pytest.raises(PrefDataError, match="not a prefdata dataset"):
        prefdata.load(path)


def test_validate_names_every_problem(small_dataset):
    with h5py.File(small_dataset, "r+") as f:
        r = f["pool/reward"][()]
        r[3] = np.nan
        del f["pool/reward"]
        f["pool/reward"] = r
        lab = f["pairs/label"][()]
        lab[0] = [2.0, -1.0]
        del f["pairs/label"]
        f["pairs/label"] = lab
        del f.attrs["teacher"]
    problems = validate(small_dataset)
    text = "\n".join(problems)
    assert "NaN" in text and "/pairs/label" in text and "'teacher'" in text
    assert len(problems) >= 3
    with pytest.raises(PrefDataError, match="NaN"):
        _ = prefdata.load(small_dataset).pool


def test_validate_words_a_bad_label_as_the_reader_does(small_dataset):
    with h5py.File(small_dataset, "r+") as f:
        lab = f["pairs/label"][()]
        lab[5] = [np.inf, 0.0]
        del f["pairs/label"]
        f["pairs/label"] = lab
    assert validate(small_dataset) == ["/pairs/label contains NaN or infinite values"]
    with PreferenceDataset(small_dataset) as ds, pytest.raises(PrefDataError) as refused:
        ds.pair_arrays([0])
    assert str(refused.value) == f"{small_dataset}: /pairs/label contains NaN or infinite values"


@pytest.mark.parametrize("name, message", [("", "no dataset path given"), ("x" * 300 + ".h5", "cannot be read")])
def test_reader_and_validate_refuse_a_path_alike(tmp_path, name, message):
    path = str(tmp_path / name) if name else name
    for opening in (PreferenceDataset, validate):
        with pytest.raises(PrefDataError, match=message):
            opening(path)


def _pool(obs_dim=3, n=2, T=10):
    g = np.random.default_rng(0)
    return EpisodeSet(obs=g.random((n * T, obs_dim)), act=g.random((n * T, 2)), reward=g.random(n * T),
                      offsets=np.arange(n + 1) * T, source_policy=["p"] * n, source_seed=np.arange(n))


def _pairs(n=1):
    return PairTable(seg=[[0, 1]] * n, label=[[1, 0]] * n, oracle_label=[[1, 0]] * n, corrupted=[False] * n,
                     annotator=[0] * n)


ATTRS = {"segment_length": 4, "env": "x", "env_id": "x", "episode_length": 10, "teacher": "oracle",
         "annotators": [{"id": 0, "name": "oracle"}], "obs_keys": ["s"], "n_skipped": 0, "seed": 0, "command": "test"}


def test_dims_that_do_not_match_are_refused_and_nothing_is_written(tmp_path):
    out = tmp_path / "bad.h5"
    with pytest.raises(PrefDataError, match="obs dim"):
        write_dataset(out, _pool(3), _pool(4), np.array([0, 1]), np.array([0, 2]), _pairs(), ATTRS)
    with pytest.raises(PrefDataError, match="run past the end"):
        write_dataset(out, _pool(3), None, np.array([0, 1]), np.array([0, 8]), _pairs(), ATTRS)
    assert list(tmp_path.iterdir()) == []


def test_nan_in_episodes_is_refused():
    g = np.random.default_rng(0)
    reward = g.random(10)
    reward[4] = np.nan
    with pytest.raises(PrefDataError, match="reward contains NaN"):
        EpisodeSet(obs=g.random((10, 2)), act=g.random((10, 1)), reward=reward, offsets=[0, 10],
                   source_policy=["p"], source_seed=[0])


def test_labels_must_be_distributions():
    with pytest.raises(PrefDataError, match=r"\[0, 1\]"):
        PairTable(seg=[[0, 1]], label=[[1.5, -0.5]], oracle_label=[[1, 0]], corrupted=[False], annotator=[0])


def test_no_overwrite_without_force(small_dataset):
    before = small_dataset.read_bytes()
    with pytest.raises(PrefDataError, match="--force"):
        make_dataset(small_dataset, seed=9)
    assert small_dataset.read_bytes() == before


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    import prefdata.format.write

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(prefdata.format.write, "write_episode_store", boom)
    with pytest.raises(RuntimeError):
        make_dataset(tmp_path / "x.h5")
    assert list(tmp_path.iterdir()) == []


def test_bounded_reading_does_not_touch_pairs_until_asked(small_dataset):
    ds = prefdata.load(small_dataset)
    assert ds._pool is None and ds._table is None  # opening reads attributes only
    ds.pair_arrays([0])
    assert ds._pool is not None
    ds.close()


def test_synthetic_source_is_deterministic_and_spans_returns():
    src = SyntheticSource(episode_length=50)
    a, b = src.episodes(8, seed=1), src.episodes(8, seed=1)
    np.testing.assert_array_equal(a.obs, b.obs)
    returns = a.returns()
    assert returns.max() - returns.min() > 10  # good and bad episodes
    with pytest.raises(PrefDataError):
        src.episodes(0, seed=1)


def test_missing_heldout_is_a_warning_not_an_error(tmp_path):
    from prefdata.validate import is_error

    path = write_dataset(tmp_path / "noheld.h5", _pool(3), None, np.array([0, 1]), np.array([0, 2]), _pairs(), ATTRS)
    problems = validate(path)
    assert any("no /heldout" in p for p in problems)
    assert not [p for p in problems if is_error(p)]
    with prefdata.load(path) as ds, pytest.raises(PrefDataError, match="no held-out"):
        _ = ds.heldout


@pytest.mark.parametrize("teacher", ["mistake", "beta=1,eps_mistake=0.2,eps_skip=0.1,eps_equal=0.1", "gap"])
def test_chunked_generation_gives_the_same_file_as_one_piece(tmp_path, monkeypatch, teacher):
    """Segment draws, teacher sums and random draws are made in chunks to bound memory; chunks of a
    few pairs must give the bytes of one chunk over all pairs."""
    import prefdata.generate
    import prefdata.teachers

    make_dataset(tmp_path / "whole.h5", teacher=teacher, n=300)
    monkeypatch.setattr(prefdata.generate, "_CHUNK", 7)
    monkeypatch.setattr(prefdata.teachers, "_DRAWS", 5)
    make_dataset(tmp_path / "chunked.h5", teacher=teacher, n=300)
    assert filecmp.cmp(tmp_path / "whole.h5", tmp_path / "chunked.h5", shallow=False)


def test_validate_finds_a_flipped_byte_inside_an_array(small_dataset, tmp_path):
    """The arrays' checksums stored at write time: a byte flipped inside an array's data (which HDF5
    does not see) fails ``validate``, naming the array; the unchanged file passes."""
    from prefdata.format.digest import ATTR

    with h5py.File(small_dataset, "r") as f:
        assert ATTR in f.attrs
        reward = f["pool/reward"][()]
    reward[7] = np.nextafter(reward[7], np.float32(np.inf))  # one bit of one value
    with h5py.File(small_dataset, "r+") as f:
        f["pool/reward"][...] = reward
    assert validate(small_dataset) == ["array pool/reward: its bytes differ from those written (checksum mismatch)"]
    with prefdata.load(small_dataset) as ds:  # reading checks nothing: it stays fast
        assert ds.pool.reward[7] == reward[7]


def test_a_file_without_checksums_is_valid_and_reported_unchecked(small_dataset):
    from prefdata.format.digest import ATTR
    from prefdata.validate import is_error

    with h5py.File(small_dataset, "r+") as f:
        del f.attrs[ATTR]
    problems = validate(small_dataset)
    assert len(problems) == 1 and not is_error(problems[0]) and "unchecked" in problems[0]
    with h5py.File(small_dataset, "r+") as f:
        f.attrs[ATTR] = "{not json"
    assert validate(small_dataset) == [f"attribute {ATTR!r} is damaged: not the JSON table of array checksums "
                                       "it was written as"]
