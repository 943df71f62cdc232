"""Human labelling without a browser: query files, answer logs, the web app, collect, agreement."""

from __future__ import annotations

import json
import socket

import h5py
import numpy as np
import pytest
from annotate_data import walker_queries

from prefdata.annotate.answers import AnswerLog, annotation_dir, read_log
from prefdata.annotate.collect import collect
from prefdata.annotate.queries import PairsConfig, make_pairs
from prefdata.annotate.server import AnnotateConfig, AnnotationSession, bind, create_app, parse_subset
from prefdata.cli import main
from prefdata.common.errors import PrefDataError
from prefdata.format import file_hash, load
from prefdata.generate import GenerateConfig, generate
from prefdata.synthetic import SyntheticSource
from prefdata.teachers import Annotator, parse_teacher
from prefdata.validate import validate

TOKEN = "t" * 24


@pytest.fixture(scope="module")
def walker(tmp_path_factory):
    return walker_queries(tmp_path_factory.mktemp("walker") / "walker.h5", n_pairs=6, teacher="mistake")


@pytest.fixture
def dataset(walker, tmp_path):
    """A fresh copy of the walker query file, so answers of one test never reach another."""
    path = tmp_path / "walker.h5"
    path.write_bytes(walker.read_bytes())
    return path


def session(path, name="alice", **kw) -> AnnotationSession:
    s = AnnotationSession(AnnotateConfig(dataset=str(path), annotator=name, token=TOKEN, **kw))
    s.open()
    return s


# ----------------------------------------------------------------------------------------- queries

def test_pairs_without_teacher_store_queries_and_no_labels(tmp_path):
    source = SyntheticSource()
    config = PairsConfig(n_pairs=30, n_pool_episodes=3, n_heldout=2, seed=4)
    a = make_pairs(source, config, tmp_path / "a.h5")
    b = make_pairs(SyntheticSource(), config, tmp_path / "b.h5")
    assert file_hash(a) == file_hash(b)
    assert validate(a) == []
    with load(a) as ds:
        assert len(ds) == 0 and ds.attrs["teacher"] == "none"
        assert ds.queries.shape == (30, 2)
        queries_seg = ds.segment_index
    # The same seed gives the same segments as `prefdata generate`.
    g = generate(SyntheticSource(), GenerateConfig(n_pairs=30, n_pool_episodes=3, n_heldout=2, seed=4,
                                                   annotators=[Annotator("oracle", parse_teacher("oracle"))]),
                 tmp_path / "g.h5")
    with load(g) as ds:
        assert np.array_equal(ds.segment_index[0], queries_seg[0])
        assert np.array_equal(ds.segment_index[1], queries_seg[1])


def test_pairs_with_a_teacher_keep_its_labels_beside_the_queries(walker):
    with load(walker) as ds:
        assert ds.attrs["teacher"] == "mistake"
        assert len(ds) == 6 and ds.queries.shape == (6, 2)
        assert ds.table.seg.tolist() == ds.queries.tolist()
        assert ds.pool.physics is not None and ds.pool.physics_layout["env"] == "walker"


def test_pairs_cli_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "p.h5"
    out.write_bytes(b"someone's file")
    args = ["pairs", "--env", "walker", "--n", "5", "--episodes", "2", "--heldout", "0", "--out", str(out), "--json"]
    assert main(args) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_bytes() == b"someone's file"


# ----------------------------------------------------------------------------------------- answer logs

def test_answer_log_replays_answers_and_undo(tmp_path):
    path = tmp_path / "a.jsonl"
    with AnswerLog(path, "alice", 5, "fp") as log:
        log.answer(0, "left", (0, 1))
        log.answer(1, "equal", (2, 3))
        log.undo()
        log.answer(1, "right", (2, 3))
        log.answer(2, "skip", (4, 5))
    header, current, order = read_log(path)
    assert header["fingerprint"] == "fp"
    assert {q: a.answer for q, a in current.items()} == {0: "left", 1: "right", 2: "skip"}
    assert order == [0, 1, 2]


def test_a_torn_last_line_is_dropped_and_cut(tmp_path):
    path = tmp_path / "a.jsonl"
    with AnswerLog(path, "alice", 5, "fp") as log:
        log.answer(0, "left", (0, 1))
    with open(path, "ab") as f:
        f.write(b'{"type": "answer", "query": 1, "ans')  # a crash in the middle of a write
    with AnswerLog(path, "alice", 5, "fp") as log:
        assert set(log.current) == {0}
        log.answer(1, "right", (2, 3))
    assert {q: a.answer for q, a in read_log(path)[1].items()} == {0: "left", 1: "right"}


def test_one_annotator_cannot_run_two_servers_on_one_log(tmp_path):
    path = tmp_path / "a.jsonl"
    with AnswerLog(path, "alice", 5, "fp"):
        with pytest.raises(PrefDataError, match="already labelling"):
            AnswerLog(path, "alice", 5, "fp")


def test_a_log_for_other_queries_is_refused(tmp_path):
    path = tmp_path / "a.jsonl"
    AnswerLog(path, "alice", 5, "fp").close()
    with pytest.raises(PrefDataError, match="other queries"):
        AnswerLog(path, "alice", 5, "another")


def test_bad_annotator_names_are_refused():
    with pytest.raises(PrefDataError, match="not allowed"):
        AnnotateConfig(dataset="x.h5", annotator="../evil")


def test_subsets_split_the_queries():
    parts = [parse_subset(f"{k}/3", 10) for k in (1, 2, 3)]
    assert sorted(sum(parts, [])) == list(range(10))
    with pytest.raises(PrefDataError, match="K/N"):
        parse_subset("4/3", 10)


# ----------------------------------------------------------------------------------------- web app

@pytest.mark.slow
def test_two_annotators_at_once_keep_separate_answers(dataset):
    alice, bob = session(dataset, "alice"), session(dataset, "bob")
    try:
        alice.answer(0, "left")
        bob.answer(0, "right")
        alice.answer(1, "equal")
    finally:
        alice.close()
        bob.close()
    folder = annotation_dir(dataset)
    assert {q: a.answer for q, a in read_log(folder / "alice.jsonl")[1].items()} == {0: "left", 1: "equal"}
    assert {q: a.answer for q, a in read_log(folder / "bob.jsonl")[1].items()} == {0: "right"}


def test_web_app_checks_token_and_requests(dataset):
    s = session(dataset)
    try:
        client = create_app(s).test_client()
        base = f"/a/{TOKEN}/"
        assert client.get("/a/wrong-token-wrong/api/state").status_code == 403
        assert client.get("/").status_code in (403, 404)
        assert client.get(base).status_code == 200
        state = client.get(base + "api/state").get_json()
        assert state["query"] == 0 and state["total"] == 6
        log = annotation_dir(dataset) / "alice.jsonl"
        before = log.read_bytes()
        assert client.post(base + "api/answer", json={"query": 99, "answer": "left"}).status_code == 404
        assert client.post(base + "api/answer", json={"query": 0, "answer": "maybe"}).status_code == 400
        assert client.post(base + "api/answer", json={"query": "0", "answer": "left"}).status_code == 400
        assert client.post(base + "api/answer", data="not json").status_code == 400
        assert client.post(base + "api/undo", json={}).status_code == 409
        assert client.post(f"/a/{'x' * 24}/api/answer", json={"query": 0, "answer": "left"}).status_code == 403
        assert log.read_bytes() == before
        r = client.post(base + "api/answer", json={"query": 0, "answer": "left"})
        assert r.status_code == 200 and r.get_json()["query"] == 1
        assert client.post(base + "api/answer", json={"query": 0, "answer": "right"}).status_code == 409
        clip = client.get(base + "clip/1/right.jpg")
        assert clip.status_code == 200 and clip.data[:2] == b"\xff\xd8"
        assert client.get(base + "clip/99/left.jpg").status_code == 404
    finally:
        s.close()


def test_clips_show_the_segment_frames(dataset):
    import io

    from PIL import Image

    s = session(dataset, width=64, height=48)
    try:
        strip = Image.open(io.BytesIO(s.clip(0, "left").read_bytes()))
        assert strip.size == (64 * 8, 48)
        pixels = np.asarray(strip, dtype=np.float32).reshape(48, 8, 64, 3)
        # A walker moving under random actions: consecutive frames differ.
        assert np.abs(np.diff(pixels, axis=1)).mean() > 0.5
    finally:
        s.close()


def test_a_port_in_use_is_a_clear_error():
    taken = socket.create_server(("127.0.0.1", 0))
    try:
        with pytest.raises(PrefDataError, match="in use"):
            bind("127.0.0.1", taken.getsockname()[1])
    finally:
        taken.close()


def test_annotate_refuses_a_port_in_use_before_writing(dataset, capsys):
    taken = socket.create_server(("127.0.0.1", 0))
    try:
        code = main(["annotate", str(dataset), "--annotator", "alice", "--port", str(taken.getsockname()[1])])
    finally:
        taken.close()
    assert code == 2 and "in use" in capsys.readouterr().err
    assert not annotation_dir(dataset).exists()


def test_a_file_without_physics_cannot_be_rendered(tmp_path, capsys):
    path = generate(SyntheticSource(), GenerateConfig(n_pairs=5, n_pool_episodes=2, n_heldout=0,
                                                      annotators=[Annotator("oracle", parse_teacher("oracle"))]),
                    tmp_path / "old.h5")
    assert main(["annotate", str(path), "--annotator", "alice", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "no physics state" in err and "cannot be rendered" in err
    assert not annotation_dir(path).exists()


@pytest.mark.parametrize("layout, message", [
    ({"domain": "atari", "env": "pong", "nq": 9, "nv": 9}, "supports DMControl"),
    ({"domain": "dmc", "env": "no-such-domain", "nq": 9, "nv": 9}, "not a DMControl domain"),
    ({"domain": "dmc", "env": "quadruped", "nq": 9, "nv": 9}, "belongs to another model"),
    ({"domain": "metaworld", "env": "no-such-task", "nq": 9, "nv": 9}, "not a Meta-world task"),
])
def test_physics_of_another_env_is_refused(dataset, layout, message, capsys):
    with h5py.File(dataset, "r+") as f:
        f["pool"].attrs["physics_layout"] = json.dumps(layout)
    code = main(["annotate", str(dataset), "--annotator", "alice", "--port", "0"])
    assert code == 2 and message in capsys.readouterr().err
    assert not annotation_dir(dataset).exists()


# ----------------------------------------------------------------------------------------- collect

@pytest.mark.slow
def test_collect_writes_one_row_per_answer_with_annotator_ids(dataset, tmp_path):
    alice, bob = session(dataset, "alice"), session(dataset, "bob")
    try:
        for q, a in enumerate(["left", "right", "equal", "skip"]):
            alice.answer(q, a)
        bob.answer(0, "right")
        bob.answer(2, "left")
    finally:
        alice.close()
        bob.close()
    out = collect(dataset, tmp_path / "labelled.h5")
    assert validate(out) == []
    with load(out) as ds, load(dataset) as src:
        t = ds.table
        names = [a["name"] for a in ds.attrs["annotators"]]
        assert names == ["alice", "bob"] and all(a["kind"] == "human" for a in ds.attrs["annotators"])
        rows = {(int(np.flatnonzero((src.queries == s).all(1))[0]), names[k]): tuple(y)
                for s, k, y in zip(t.seg, t.annotator, t.label)}
        assert rows == {(0, "alice"): (1.0, 0.0), (1, "alice"): (0.0, 1.0), (2, "alice"): (0.5, 0.5),
                        (0, "bob"): (0.0, 1.0), (2, "bob"): (1.0, 0.0)}
        assert ds.attrs["n_skipped"] == 1
        oracle = src.table.oracle_label  # the simulated teacher's rows cover every query
        seg_to_oracle = {tuple(s): tuple(y) for s, y in zip(src.table.seg, oracle)}
        assert all(tuple(y) == seg_to_oracle[tuple(s)] for s, y in zip(t.seg, t.oracle_label))
        arrays = ds.pair_arrays()
        assert arrays["obs"].shape[:3] == (5, 2, ds.segment_length)
    with pytest.raises(PrefDataError, match="already exists"):
        collect(dataset, out)
    again = collect(dataset, tmp_path / "again.h5")
    assert file_hash(again) == file_hash(out)
    collect(dataset, out, annotators=["bob"], force=True)
    with load(out) as ds:
        assert len(ds) == 2 and [a["name"] for a in ds.attrs["annotators"]] == ["bob"]


def test_a_generated_file_with_physics_is_annotated_on_its_pairs(tmp_path):
    from annotate_data import WalkerSource

    path = generate(WalkerSource(), GenerateConfig(n_pairs=3, n_pool_episodes=2, n_heldout=0,
                                                   annotators=[Annotator("oracle", parse_teacher("oracle"))]),
                    tmp_path / "generated.h5")
    s = session(path)
    try:
        assert s.state()["total"] == 3
        s.answer(0, "right")
    finally:
        s.close()
    out = collect(path, tmp_path / "labelled.h5")
    with load(out) as ds, load(path) as src:
        assert ds.table.seg.tolist() == [src.table.seg[0].tolist()]


def test_collect_without_answers_is_an_error(dataset, tmp_path):
    with pytest.raises(PrefDataError, match="no answers"):
        collect(dataset, tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


# ----------------------------------------------------------------------------------------- agreement

def _fleiss_by_hand(answers: np.ndarray) -> float:
    """Fleiss (1971) written out, for (Q, R) codes with every rater answering every query."""
    counts = np.stack([(answers == c).sum(1) for c in range(3)], 1).astype(float)
    n = answers.shape[1]
    p_j = counts.sum(0) / counts.sum()
    P_i = ((counts ** 2).sum(1) - n) / (n * (n - 1))
    return (P_i.mean() - (p_j ** 2).sum()) / (1 - (p_j ** 2).sum())


@pytest.mark.slow
def test_agreement_between_people_and_with_the_oracle(dataset, capsys):
    from sklearn.metrics import cohen_kappa_score

    from prefdata.annotate.agreement import agreement
    from prefdata.annotate.queries import oracle_answers

    with load(dataset) as ds:
        oracle = oracle_answers(ds, ds.queries)
    rng = np.random.default_rng(0)
    codes = {"alice": oracle.copy(), "bob": 1 - oracle, "carol": rng.integers(0, 3, len(oracle))}
    names = ("left", "right", "equal")
    for name, answers in codes.items():
        s = session(dataset, name)
        try:
            for q, c in enumerate(answers):
                s.answer(q, names[c])
        finally:
            s.close()
    report = agreement(dataset)
    raters = {r["name"]: r for r in report["raters"]}
    assert raters["alice"]["oracle_agreement"] == 1.0 and raters["alice"]["kind"] == "human"
    assert raters["bob"]["oracle_agreement"] == 0.0
    assert raters["mistake"]["kind"] == "simulated"
    pair = next(p for p in report["pairwise"] if (p["a"], p["b"]) == ("alice", "carol"))
    assert pair["n"] == len(oracle)
    assert pair["kappa"] == pytest.approx(cohen_kappa_score(codes["alice"], codes["carol"], labels=[0, 1, 2]))
    people = np.stack([codes[n] for n in ("alice", "bob", "carol")], 1)
    assert report["fleiss"]["over"] == ["alice", "bob", "carol"]
    assert report["fleiss"]["kappa"] == pytest.approx(_fleiss_by_hand(people))
    # alice and bob always disagree, so carol decides every majority, except where she says equal (a tie).
    assert report["majority"]["n_answered"] == int(np.sum(codes["carol"] != 2))
    assert report["majority"]["oracle_agreement"] == raters["carol"]["oracle_agreement"]
    assert main(["agreement", str(dataset), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_queries"] == len(oracle)


def test_agreement_of_a_collected_file_matches_its_logs(dataset, tmp_path):
    from prefdata.annotate.agreement import agreement

    for name, answers in (("alice", ["left", "right", "equal"]), ("bob", ["left", "left", "skip"])):
        s = session(dataset, name)
        try:
            for q, a in enumerate(answers):
                s.answer(q, a)
        finally:
            s.close()
    out = collect(dataset, tmp_path / "labelled.h5")
    from_logs = {p["a"] + "/" + p["b"]: p for p in agreement(dataset)["pairwise"]}
    from_file = {p["a"] + "/" + p["b"]: p for p in agreement(out)["pairwise"]}
    assert from_file["alice/bob"] == from_logs["alice/bob"]
    assert from_file["alice/bob"]["n"] == 2 and from_file["alice/bob"]["agreement"] == 0.5


def test_agreement_without_any_labels_is_an_error(tmp_path):
    from prefdata.annotate.agreement import agreement

    path = make_pairs(SyntheticSource(), PairsConfig(n_pairs=4, n_pool_episodes=2, n_heldout=0), tmp_path / "q.h5")
    with pytest.raises(PrefDataError, match="no labels"):
        agreement(path)


@pytest.mark.slow
def test_metaworld_state_renders_the_scene_placed_by_the_episode_seed():
    from prefdata.annotate.render import FrameRenderer, scene_for

    scene = scene_for({"domain": "metaworld", "env": "window-open", "nq": 10, "nv": 10, "nmocap": 1})
    import mujoco

    state = mujoco.MjData(scene.model)
    mujoco.mj_resetData(scene.model, state)
    row = np.concatenate([state.qpos, state.qvel, state.mocap_pos.ravel(), state.mocap_quat.ravel()])
    moved = row.copy()
    moved[:7] += 0.3  # the arm's joints: the picture must change
    renderer = FrameRenderer(scene, 64, 48)
    try:
        a, b = renderer.frames(np.stack([row, moved]), episode_seed=0)
        other_task = renderer.frames(row[None], episode_seed=1)[0]
    finally:
        renderer.close()
    assert a.shape == (48, 64, 3) and a.std() > 10
    assert np.abs(a.astype(int) - b).mean() > 1
    # Another seed is another task variant: the window stands elsewhere although the state is the same.
    assert np.abs(a.astype(int) - other_task).mean() > 0.5


def test_swapped_sides_store_answers_for_the_segments(dataset):
    s = session(dataset, "dora", swap_sides=True)
    try:
        swapped = [q for q in range(6) if s.swapped(q)]
        straight = [q for q in range(6) if not s.swapped(q)]
        assert swapped and straight  # six queries: both kinds occur for this name
        client = create_app(s).test_client()
        base = f"/a/{TOKEN}/"
        q = swapped[0]
        # The page's left clip is the query's second segment.
        assert client.get(base + f"clip/{q}/left.jpg").data == s.worker.clip(int(s.queries[q][1])).read_bytes()
        for query in range(6):
            assert client.post(base + "api/answer", json={"query": query, "answer": "left"}).status_code == 200
        assert client.get(base + "api/state").get_json()["last"]["answer"] == "left"
    finally:
        s.close()
    _, current, _ = read_log(annotation_dir(dataset) / "dora.jsonl")
    assert {q: current[q].answer for q in range(6)} == {q: "right" if q in swapped else "left" for q in range(6)}
    events = [json.loads(line) for line in (annotation_dir(dataset) / "dora.jsonl").read_text().splitlines()[1:]]
    assert [e.get("shown_swapped", False) for e in events] == [q in swapped for q in range(6)]


def test_only_loopback_hosts_go_without_the_plain_http_warning():
    from prefdata.annotate.server import is_loopback

    assert all(is_loopback(h) for h in ("127.0.0.1", "127.0.0.2", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "192.168.1.5", "example.org"))


def test_the_annotate_command_builds_its_options_from_annotate_config():
    import argparse
    import dataclasses

    from prefdata.annotate.commands import register

    sub = argparse.ArgumentParser().add_subparsers()
    register(sub)
    parser = sub.choices["annotate"]
    options = {a.dest for a in parser._actions if a.option_strings and a.dest != "help"}
    assert options == {f.name for f in dataclasses.fields(AnnotateConfig)} - {"dataset", "token"}
    args = parser.parse_args(["q.h5", "--annotator", "alice", "--port", "0", "--fps", "10", "--swap-sides"])
    config = AnnotateConfig(dataset=args.dataset, **{n: getattr(args, n) for n in options})
    assert config == AnnotateConfig("q.h5", "alice", port=0, fps=10.0, swap_sides=True)


def test_an_answer_the_disk_refuses_is_cut_back_and_the_next_one_is_whole(tmp_path):
    """A full disk (here a file-size limit) under the answer log: the answer is refused in one
    PrefDataError, the log ends at its last whole line, and once there is room the next answer
    follows cleanly."""
    import subprocess
    import sys

    log = tmp_path / "a.jsonl"
    code = f"""
import resource, os
from prefdata.annotate.answers import AnswerLog
from prefdata.common.errors import PrefDataError
log = AnswerLog({str(log)!r}, "alice", 5, "fp")
log.answer(0, "left", (0, 1))
size = os.path.getsize({str(log)!r})
resource.setrlimit(resource.RLIMIT_FSIZE, (size + 20, resource.RLIM_INFINITY))
try:
    log.answer(1, "right", (2, 3))
    print("saved?!")
except PrefDataError as e:
    print("refused:", e)
assert os.path.getsize({str(log)!r}) == size
resource.setrlimit(resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
log.answer(2, "equal", (4, 5))
log.close()
"""
    import signal
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       preexec_fn=lambda: signal.signal(signal.SIGXFSZ, signal.SIG_IGN))
    assert r.returncode == 0, r.stderr
    assert "refused:" in r.stdout and "could not be saved" in r.stdout
    header, current, order = read_log(log)
    assert {q: a.answer for q, a in current.items()} == {0: "left", 2: "equal"} and order == [0, 2]
