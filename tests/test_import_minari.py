"""Minari datasets (both readers), offline sources for ``generate``, and ``prefdata.load`` dispatch."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import prefdata
from prefdata.cli import main
from prefdata.common.errors import PrefDataError
from prefdata.format import file_hash
from prefdata.importers import ImportConfig, TemporaryDataset, import_dataset, read
from prefdata.sources import resolve
from tests.import_builders import d4rl_arrays, make_minari, write_d4rl

LENGTHS = [20, 35, 15, 40, 30, 25, 50, 45, 10, 60]


@pytest.fixture(autouse=True)
def minari_home(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def _episodes(ds):
    return list(ds.pool) + (list(ds.heldout) if ds.has_heldout else [])


def test_both_readers_give_the_buffers(tmp_path):
    buffers = make_minari("test/box-v0", LENGTHS)
    results = {}
    for reader in ("minari", "h5py"):
        imported = read("minari", ["test/box-v0"], ImportConfig(reader=reader, heldout_fraction=0.2))
        assert imported.attrs["minari_reader"] == reader
        results[reader] = imported
    a, b = results["minari"], results["h5py"]
    for key in ("obs", "act", "reward", "offsets", "source_seed"):
        np.testing.assert_array_equal(getattr(a.pool, key), getattr(b.pool, key))
    assert a.heldout.n_episodes == b.heldout.n_episodes == 2
    by_seed = {buf.seed: buf for buf in buffers}
    for ep in list(a.pool) + list(a.heldout):
        buf = by_seed[ep.source_seed]
        np.testing.assert_array_equal(ep.obs, buf.observations[:-1])
        np.testing.assert_array_equal(ep.act, buf.actions)
        np.testing.assert_array_equal(ep.reward, buf.rewards.astype(np.float32))


def test_dict_observations_are_flattened_in_key_order(tmp_path):
    buffers = make_minari("test/dict-v0", [12, 9], dict_obs=True)
    for reader in ("minari", "h5py"):
        imported = read("minari", ["test/dict-v0"], ImportConfig(reader=reader, heldout_fraction=0.0))
        assert imported.attrs["obs_keys"] == ["observations/a_pos[3]", "observations/b_vel[2]"]
        first = buffers[0].observations
        np.testing.assert_array_equal(imported.pool.episode(0).obs,
                                      np.concatenate([first["a_pos"], first["b_vel"]], axis=1)[:-1])


def test_load_accepts_id_and_folder_and_cleans_up(minari_home):
    make_minari("test/load-v0", LENGTHS[:4])
    for source in ("test/load-v0", str(minari_home / "test" / "load-v0"),
                   str(minari_home / "test" / "load-v0" / "data" / "main_data.hdf5")):
        ds = prefdata.load(source)
        assert isinstance(ds, TemporaryDataset) and ds.source_format == "minari"
        assert ds.pool.n_episodes + (ds.heldout.n_episodes if ds.has_heldout else 0) == 4
        tmp = ds.path
        ds.close()
        assert not tmp.exists()


def test_generate_labels_a_minari_dataset_with_a_teacher(tmp_path):
    make_minari("test/gen-v0", LENGTHS)
    argv = ["generate", "--source", "minari:test/gen-v0", "--n", "40", "--teacher", "mistake",
            "--segment-length", "8", "--episodes", "5", "--heldout", "2", "--seed", "3"]
    out = ["--out", str(tmp_path / "a.h5"), "--force"]  # the same command line twice: same bytes
    assert main(argv + out) == 0
    first = file_hash(tmp_path / "a.h5")
    assert main(argv + out) == 0
    assert file_hash(tmp_path / "a.h5") == first
    with prefdata.load(tmp_path / "a.h5") as ds:
        assert len(ds) == 40 and ds.pool.n_episodes == 5 and ds.heldout.n_episodes == 1
        assert ds.attrs["env"] == "minari:test/gen-v0"
        pool_rows = {r.tobytes() for r in ds.pool.obs}
        assert not any(r.tobytes() in pool_rows for r in ds.heldout.obs)
        p = ds.pair_arrays()
        R = p["reward"].astype(np.float64).sum(axis=2)
        wrong = (p["label"][:, 1] > 0.5) != (R[:, 0] < R[:, 1])
        np.testing.assert_array_equal(wrong, p["corrupted"])


def test_d4rl_source_split_is_disjoint_and_seeded(tmp_path):
    arrays = d4rl_arrays([40] * 30, [e % 4 == 0 for e in range(30)])
    path = write_d4rl(tmp_path / "d.hdf5", arrays)
    source = resolve(f"d4rl:{path}")
    pool = source.episodes(100, seed=1, split="pool")
    held = source.episodes(100, seed=2, split="heldout")
    assert held.n_episodes == 3 and pool.n_episodes == 27
    assert not set(pool.obs[:, 0].tolist()) & set(held.obs[:, 0].tolist())
    a, b = source.episodes(5, seed=7), source.episodes(5, seed=7)
    np.testing.assert_array_equal(a.obs, b.obs)
    assert not np.array_equal(a.obs, source.episodes(5, seed=8).obs)
    assert set(a.obs[:, 0].tolist()) <= set(pool.obs[:, 0].tolist())


def test_import_minari_cli_writes_pool_and_heldout(tmp_path):
    make_minari("test/cli-v0", LENGTHS)
    out = tmp_path / "m.h5"
    assert main(["import", "minari", "test/cli-v0", "--out", str(out), "--reader", "h5py"]) == 0
    with prefdata.load(out) as ds:
        assert ds.pool.n_episodes == 9 and ds.heldout.n_episodes == 1 and len(ds) == 0
    assert import_dataset("minari", ["test/cli-v0"], tmp_path / "n.h5", ImportConfig(heldout_fraction=0.0))


def test_h5py_reader_works_without_the_minari_package(monkeypatch):
    buffers = make_minari("test/plain-v0", LENGTHS[:3])
    monkeypatch.setitem(sys.modules, "minari", None)  # import minari now fails
    with pytest.raises(PrefDataError, match="prefdata\\[minari\\]"):
        read("minari", ["test/plain-v0"], ImportConfig(reader="minari"))
    imported = read("minari", ["test/plain-v0"], ImportConfig(heldout_fraction=0.0))
    assert imported.attrs["minari_reader"] == "h5py"
    np.testing.assert_array_equal(imported.pool.reward, np.concatenate([b.rewards for b in buffers]).astype(np.float32))


def test_load_converts_a_d4rl_file(tmp_path):
    arrays = d4rl_arrays([40] * 10, [False] * 10)
    path = write_d4rl(tmp_path / "d.hdf5", arrays)
    with prefdata.load(path) as ds:
        assert isinstance(ds, TemporaryDataset) and ds.source_format == "d4rl" and len(ds) == 0
        rows = np.concatenate([ds.pool.obs, ds.heldout.obs])
        assert sorted(rows[:, 0].tolist()) == list(range(400))
