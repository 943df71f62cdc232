"""The online sweep cell (bench.cells.online): pebble-finetune runs as grid cells, from scratch and
from a reward trained offline on the cell's dataset, through the reward-sweep command."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from bench.cells.online import resolve
from prefdata.common.errors import PrefDataError
from prefdata.common.machine import cpu_name

pytestmark = pytest.mark.slow

TINY = """
[sweep]
name = "online-tiny"
out = "sweep"
cell = "bench.cells.online"

[[datasets]]
env = "walker"
n = 30
episodes = 2
heldout = 1
segment_length = 20

[grid]
seed = [0]
baseline = ["none", "sac"]
data_seed = ["seed"]

[train]
steps = 900
seed_steps = 200
unsup_steps = 100
interval = 300
queries = 5
feedback = 10
segment_length = 20
sac_hidden = [16, 16]
sac_batch = 32
eval_every = 450
eval_episodes = 1
reward_epochs = 2
reward_hidden = 16
reward_layers = 1
"""


def _sweep(tmp_path, text, workers=1):
    (tmp_path / "g.toml").write_text(text)
    r = subprocess.run(["reward-sweep", "g.toml", "--workers", str(workers)], cwd=tmp_path, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    return [json.loads(x) for x in (tmp_path / "sweep" / "results.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    d = tmp_path_factory.mktemp("online-sweep")
    return d, _sweep(d, TINY)


def test_from_scratch_and_the_true_reward_line_as_cells(scratch):
    _, records = scratch
    done = [r for r in records if r.get("status") == "done"]
    assert len(done) == 2
    by = {r["axes"]["baseline"]: r["metrics"] for r in done}
    for m in by.values():
        assert set(m) >= {"final_return", "best_return", "return_at_0000450", "return_at_0000900", "queries_at_0000900", "wall_s"}
        assert m["final_return"] == pytest.approx(m["return_at_0000900"], abs=1e-3)  # curve.csv keeps 4 decimals
    assert by["none"]["queries"] == 10 and by["sac"]["queries"] == 0


STARTED = """
[offline]
hidden = 16
layers = 1
epochs = 2

[policy]
steps = 20
eval_every = 10
eval_episodes = 1
hidden = [16, 16]
normalize_obs = true
"""


def test_an_offline_table_trains_the_reward_first_and_fine_tunes_from_it(tmp_path):
    """[offline] trains the reward, [policy] then IQL on it, and the online run starts from both."""
    text = TINY.replace('baseline = ["none", "sac"]', 'pool_queries = [0.4]').replace(
        "sac_hidden = [16, 16]\n", "") + STARTED
    records = _sweep(tmp_path, text)
    (cell,) = [r for r in records if r.get("status") == "done"]
    m = cell["metrics"]
    assert m["pool_labels"] > 0 and m["offline_labels"] == 30
    assert m["initial_return"] == pytest.approx(m["return_at_0000000"], abs=1e-3)  # step 0 is IQL's final policy
    folder = next((tmp_path / "sweep" / "cells").iterdir())
    summary = json.loads(next(folder.rglob("online/summary.json")).read_text())
    assert summary["started_from"]["dataset"]["path"].endswith(".h5")
    assert summary["initial_policy"]["reward"] == "learned" and summary["initial_policy"]["n_updates"] == 20


def _files(folder):
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_cells_that_differ_online_share_one_start_and_get_what_their_own_would_give(tmp_path, monkeypatch):
    """Two pool_ratio settings of one seed, on two workers (both cells start at once and meet at the
    lock): the reward and the IQL start are trained once, in OUT/shared, and each cell's metrics equal
    those of the cell function run alone, training its own; a cell rerun from nothing reads the
    shared start without reopening it."""
    from bench.cells import online

    text = TINY.replace('baseline = ["none", "sac"]', "pool_ratio = [0.5, 0.0]").replace(
        "sac_hidden = [16, 16]\n", "") + STARTED
    records = {r["axes"]["pool_ratio"]: r for r in _sweep(tmp_path, text, workers=2) if r.get("status") == "done"}
    assert set(records) == {0.5, 0.0}
    (start,) = [p for p in (tmp_path / "sweep" / "shared").iterdir() if p.is_dir()]
    assert {p.name for p in start.iterdir()} == {"reward", "iql"}
    assert json.loads((start / "iql" / "summary.json").read_text())["steps"] == 20
    epochs = json.loads((start / "reward" / "summary.json").read_text())["epochs"]
    assert len((start / "reward" / "metrics.jsonl").read_text().splitlines()) == epochs  # trained once, not twice
    cells = sorted((tmp_path / "sweep" / "cells").iterdir())
    for cell in cells:
        work = cell / "work"
        assert not (work / "reward").exists() and not (work / "iql").exists()
        assert (tmp_path / json.loads((work / "start.json").read_text())["start"]).resolve() == start.resolve()

    def numbers(metrics):  # as JSON, so that a NaN (walker has no success rate) equals a NaN
        return json.dumps({k: v for k, v in metrics.items() if k != "wall_s"}, sort_keys=True)

    cell = records[0.0]
    monkeypatch.chdir(tmp_path)  # the sweep's paths are relative to where it ran
    alone = online.run(Path(cell["dataset_file"]), cell["config"], Path("alone"))
    assert (tmp_path / "alone" / "reward").is_dir() and (tmp_path / "alone" / "iql").is_dir()
    assert numbers(alone) == numbers(cell["metrics"])
    assert records[0.5]["metrics"]["initial_return"] == cell["metrics"]["initial_return"]

    before = _files(start)
    (folder,) = [c for c in cells if c.name.endswith(cell["key"][:12])]
    shutil.rmtree(folder)
    rerun = {r["axes"]["pool_ratio"]: r for r in _sweep(tmp_path, text)}
    assert numbers(rerun[0.0]["metrics"]) == numbers(cell["metrics"])
    assert _files(start) == before  # read under the lock, never trained or rewritten again

    # killed between the IQL run's summary and the removal of its INCOMPLETE flag: the next cell
    # finishes it again (resuming), rather than reading a run fine-tuning refuses as unfinished
    (start / "iql" / "INCOMPLETE").write_text("killed\n")
    shutil.rmtree(folder)
    mended = {r["axes"]["pool_ratio"]: r for r in _sweep(tmp_path, text)}
    assert numbers(mended[0.0]["metrics"]) == numbers(cell["metrics"])
    assert not (start / "iql" / "INCOMPLETE").exists()


def test_the_start_key_holds_what_the_start_depends_on_and_nothing_online(tmp_path):
    """The dataset's bytes, [offline], [policy] and the seed name the start; an online setting does not."""
    from bench.cells.online import start_folder

    data, other = tmp_path / "a.h5", tmp_path / "b.h5"
    data.write_bytes(b"pool")
    other.write_bytes(b"another pool")
    offline = resolve({"offline": {"hidden": 16}, "policy": {"steps": 20}})

    def where(config, dataset=data):
        return start_folder(dataset, config, tmp_path / "w", tmp_path / "shared")

    def variant(**change):
        config = json.loads(json.dumps(offline))
        for table, fields in change.items():
            config[table] = {**config[table], **fields}
        return config

    base = where(offline)
    assert base.parent == tmp_path / "shared" and base.name.startswith("start-")
    assert where(variant(online={"pool_ratio": 0.5, "reward_epochs": 9})) == base
    assert where(offline, other) != base
    for change in ({"online": {"seed": 1}}, {"offline": {"epochs": 3}}, {"policy": {"steps": 21}},
                   {"policy": {"reward": "zero"}}):
        assert where(variant(**change)) != base, change


def test_a_shared_start_is_held_by_one_process_at_a_time(tmp_path):
    from bench.cells.online import _held, start_folder

    assert start_folder(Path("d.h5"), {"offline": None}, tmp_path / "w", tmp_path / "shared") == tmp_path / "w"
    (tmp_path / "w" / "reward").mkdir(parents=True)  # a cell begun before starts were shared keeps its own
    assert start_folder(Path("d.h5"), {"offline": {}}, tmp_path / "w", tmp_path / "shared") == tmp_path / "w"
    folder = tmp_path / "shared" / "start-0123"
    probe = ("import fcntl, sys; f = open(sys.argv[1], 'a')\n"
             "try:\n    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)\nexcept BlockingIOError:\n    sys.exit(3)")
    with _held(folder, tmp_path / "w"):
        held = subprocess.run(["python", "-c", probe, str(tmp_path / "shared" / "start-0123.lock")])
    free = subprocess.run(["python", "-c", probe, str(tmp_path / "shared" / "start-0123.lock")])
    assert (held.returncode, free.returncode) == (3, 0)


def test_the_iql_start_is_in_a_cell_config_only_when_asked_for():
    offline = {"hidden": 16}
    assert "policy" not in resolve({"offline": offline})
    start = resolve({"offline": offline, "policy": {"steps": 50, "reward": "zero"}})["policy"]
    assert start["steps"] == 50 and start["reward"] == "zero"
    with pytest.raises(PrefDataError, match="give an \\[offline\\] table"):
        resolve({"policy": {"steps": 50}})
    with pytest.raises(PrefDataError, match="'learned' or 'zero'"):
        resolve({"offline": offline, "policy": {"reward": "true"}})


def test_settings_the_cell_owns_are_refused():
    with pytest.raises(PrefDataError, match="set by the online cell"):
        resolve({"env": "cheetah"})
    with pytest.raises(PrefDataError, match="pool_queries needs a reward run"):
        resolve({"pool_queries": 0.5})
    assert resolve({"online_teacher": "oracle"})["online"]["teacher"] == "oracle"


def test_the_agent_method_keeps_its_old_name_in_the_cell_config():
    """A cell's key hashes its config: agent_method is stored as 'method', as the committed cells
    were keyed; a grid's 'method' is refused with the new name."""
    online = resolve({"agent_method": "rune"})["online"]
    assert online["method"] == "rune" and "agent_method" not in online
    assert resolve({})["online"]["method"] == "pebble"
    with pytest.raises(PrefDataError, match="'method' is now 'agent_method'"):
        resolve({"method": "rune"})


def test_a_learner_axis_names_the_reward_learner_or_the_true_reward_line():
    mcp = resolve({"learner": "mcp"})["online"]
    assert (mcp["reward_method"], mcp["mixup"], mcp["baseline"]) == ("pebble", "mcp", "none")
    assert resolve({"learner": "rime"})["online"]["reward_method"] == "rime"
    assert resolve({"learner": "sac"})["online"]["baseline"] == "sac"
    with pytest.raises(PrefDataError, match="give one or the other"):
        resolve({"learner": "mcp", "mixup": "beta=8"})


def test_the_report_draws_the_curves_and_pairs_the_settings_by_seed(scratch):
    d, _ = scratch
    cmd = ["python", "-m", "bench.reports.online", "sweep/results.jsonl", "--out", "report/online.md",
           "--figure", "report/curves.png", "--reference", "baseline=none"]
    r = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    text = (d / "report" / "online.md").read_text()
    assert "| baseline=sac | 1 |" in text and "| baseline=none | 1 |" in text
    assert "Final return minus `baseline=none`" in text and "](curves.png)" in text
    assert f"Cells by CPU: {cpu_name()}: 2." in text  # both cells ran here, and their records say so
    assert (d / "report" / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = subprocess.run(cmd, cwd=d, capture_output=True, text=True)  # no --force: refused, nothing lost
    assert again.returncode == 2 and "already exists" in again.stderr and (d / "report" / "online.md").read_text() == text
    bad = subprocess.run(cmd[:-1] + ["learner=nothing", "--force"], cwd=d, capture_output=True, text=True)
    assert bad.returncode == 2 and "not a setting" in bad.stderr
    named = subprocess.run(cmd + ["--name", "baseline=sac", "SAC, true reward", "--name", "baseline=none", "PEBBLE",
                                  "--force"], cwd=d, capture_output=True, text=True)
    assert named.returncode == 0, named.stderr[-2000:]
    text = (d / "report" / "online.md").read_text()
    assert "| SAC, true reward | 1 |" in text and "Final return minus `PEBBLE`" in text and "baseline=sac |" not in text
    unknown = subprocess.run(cmd + ["--name", "baseline=nothing", "x", "--force"], cwd=d, capture_output=True, text=True)
    assert unknown.returncode == 2 and "--name 'baseline=nothing' is not a setting" in unknown.stderr
    assert (d / "report" / "online.md").read_text() == text  # refused before anything was written
