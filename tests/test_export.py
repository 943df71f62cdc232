"""``prefdata export``: IPL npz and Minari datasets, and round trips back through import."""

from __future__ import annotations

import numpy as np
import pytest

import prefdata
from prefdata.cli import main
from prefdata.common.errors import PrefDataError
from prefdata.importers import export_dataset, import_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "syn.h5"
    assert main(["generate", "--env", "synthetic", "--n", "60", "--teacher", "equal", "--episodes", "6",
                 "--heldout", "2", "--out", str(out), "--json"]) == 0
    return out


@pytest.fixture(autouse=True)
def minari_home(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


def test_ipl_export_holds_the_pairs_and_imports_back(tmp_path, dataset):
    out = tmp_path / "num60_q25_script_train.npz"
    assert main(["export", str(dataset), "--format", "ipl", str(out)]) == 0
    raw = np.load(out)
    assert sorted(raw.files) == ["action_1", "action_2", "label", "obs_1", "obs_2"]
    with prefdata.load(dataset) as ds:
        p = ds.pair_arrays()
    np.testing.assert_array_equal(raw["obs_1"], p["obs"][:, 0])
    np.testing.assert_array_equal(raw["action_2"], p["act"][:, 1])
    assert raw["label"].dtype == np.float64
    np.testing.assert_array_equal(raw["label"], p["label"][:, 1])
    assert set(np.unique(raw["label"]).tolist()) <= {0.0, 0.5, 1.0}
    with prefdata.load(out) as back:
        q = back.pair_arrays()
        np.testing.assert_array_equal(q["obs"], p["obs"])
        np.testing.assert_array_equal(q["label"], p["label"])


def test_minari_export_opens_with_minari_and_imports_back(tmp_path, dataset, minari_home):
    import minari

    assert main(["export", str(dataset), "--format", "minari", "prefdata/syn-v0"]) == 0
    m = minari.load_dataset("prefdata/syn-v0")
    with prefdata.load(dataset) as ds:
        pool = ds.pool
        assert m.total_episodes == pool.n_episodes
        for e, ep in enumerate(m.iterate_episodes()):
            mine = pool.episode(e)
            np.testing.assert_array_equal(ep.observations[:-1], mine.obs)
            np.testing.assert_array_equal(ep.observations[-1], mine.obs[-1])
            np.testing.assert_array_equal(ep.actions, mine.act)
            np.testing.assert_array_equal(ep.rewards, mine.reward)
            assert ep.truncations[-1] and not ep.terminations.any()
        back = import_dataset("minari", ["prefdata/syn-v0"], tmp_path / "back.h5")
        with prefdata.load(back) as b:
            rows = np.concatenate([b.pool.obs] + ([b.heldout.obs] if b.has_heldout else []))
            assert sorted(map(bytes, rows)) == sorted(map(bytes, pool.obs))
    assert (minari_home / "prefdata" / "syn-v0" / "data" / "metadata.json").is_file()


def test_existing_outputs_need_force(tmp_path, dataset):
    out = tmp_path / "x.npz"
    export_dataset(dataset, "ipl", str(out))
    with pytest.raises(PrefDataError, match="--force"):
        export_dataset(dataset, "ipl", str(out))
    export_dataset(dataset, "ipl", str(out), force=True)
    export_dataset(dataset, "minari", "prefdata/f-v0")
    with pytest.raises(PrefDataError, match="--force"):
        export_dataset(dataset, "minari", "prefdata/f-v0")
    export_dataset(dataset, "minari", "prefdata/f-v0", force=True)


def test_bad_minari_id_and_unknown_format(tmp_path, dataset, capsys):
    assert main(["export", str(dataset), "--format", "minari", "not a valid id"]) == 2
    assert "Malformed dataset ID" in capsys.readouterr().err
    with pytest.raises(PrefDataError, match="cannot export"):
        export_dataset(dataset, "pt", str(tmp_path / "x"))
