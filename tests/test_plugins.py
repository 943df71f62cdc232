"""Plug-ins by entry point (prefdata.common.plugins): the built-ins are registered as outside
packages are; an outside package found through its metadata alone adds a reward learner, a teacher
corruption and an importer; a broken, mistyped or doubly claimed plug-in is one line naming it.

The outside packages here are distributions written into a temporary folder (a ``*.dist-info``
with ``entry_points.txt`` beside the module) and put on ``PYTHONPATH`` of a subprocess, which is
how an installed package is found; the example package of examples/external-learner is installed
the same way in tests/test_reward_bench.py."""

import os
import subprocess
import sys
import textwrap

import pytest

from prefdata.common.errors import PrefDataError
from prefdata.importers import FORMATS
from prefdata.teachers import CORRUPTIONS, parse_teacher
from reward_learning.methods import METHODS, parse_method


def test_the_built_ins_are_entry_points_of_this_distribution():
    from importlib import metadata

    for group, registry, names in (
            ("reward_learning.methods", METHODS, {"pebble", "surf", "smooth", "gce", "sce", "forward", "coteach", "rime"}),
            ("prefdata.corruptions", CORRUPTIONS, {"gap", "biased", "adversarial"}),
            ("prefdata.importers", FORMATS, {"minari", "d4rl", "pt", "uni-rlhf", "ipl", "imitation"})):
        ours = {ep.name for ep in metadata.entry_points(group=group) if ep.dist and ep.dist.metadata["Name"] == "prefdata"}
        assert ours == names and names <= set(registry)
        for name in names:
            assert registry[name] is not None  # each loads and passes its kind's check


def test_unknown_names_list_what_is_installed():
    with pytest.raises(PrefDataError, match=r"unknown method 'nope'; installed: coteach, forward, gce, pebble"):
        parse_method("nope")
    with pytest.raises(PrefDataError, match=r"corruptions: adversarial, biased, gap"):
        parse_teacher("nope")


def test_a_corruption_registered_in_process_is_a_teacher_preset():
    import numpy as np

    from prefdata.teachers import Corruption, Thresholds, label_pairs

    def flip_all(pairs, rate, rng):
        return ~pairs.second

    CORRUPTIONS.register("flipall", Corruption("flipall", flip_all, "flips every label", default_rate=1.0))
    try:
        params = parse_teacher("flipall")
        assert params.noise == "flipall" and params.eps_noise == 1.0
        assert parse_teacher("flipall,eps=0.5").eps_noise == 0.5
        rng = np.random.default_rng(0)
        r0, r1 = rng.random((50, 5)), rng.random((50, 5))
        labels = label_pairs(r0, r1, params, Thresholds(0.0, 5, 5, 0.0, 0.0, 0.0), rng)
        assert labels.corrupted.all() and (labels.label.argmax(1) == (r0.sum(1) > r1.sum(1))).all()
        with pytest.raises(PrefDataError, match="already installed"):
            CORRUPTIONS.register("gap", Corruption("gap", flip_all, "x"))
    finally:
        CORRUPTIONS.unregister("flipall")
    with pytest.raises(PrefDataError, match="unknown teacher 'flipall'"):
        parse_teacher("flipall")


PLUGIN = textwrap.dedent('''
    import numpy as np
    from prefdata.teachers import Corruption
    from reward_learning.methods.base import Method


    class Halve(Method):
        """PEBBLE with every pair's loss halved."""
        name = "halve"

        def weights(self, idx, x, y, peer):
            import torch
            return torch.full(idx.shape, 0.5)


    def _flip_first(pairs, rate, rng):
        second = pairs.second.copy()
        second[: int(round(rate * len(second)))] ^= True
        return second


    FLIP_FIRST = Corruption("flipfirst", _flip_first, "flips the first eps share of pairs")
    NOT_A_METHOD = 42


    class Misnamed(Method):
        name = "other"
''')


def distribution(root, name, entry_points, module_source=PLUGIN):
    """A distribution ``name`` in ``root`` as pip would leave it: the module and its dist-info."""
    (root / f"{name}.py").write_text(module_source)
    info = root / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)
    return root


def run_py(code, root, cwd):
    """``code`` in a fresh interpreter that finds the distributions in ``root`` (as installed ones)."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, env=env)


def test_an_installed_distribution_adds_a_learner_and_a_corruption(tmp_path):
    (tmp_path / "site").mkdir()
    root = distribution(tmp_path / "site", "myplug", textwrap.dedent('''
        [reward_learning.methods]
        halve = myplug:Halve
        [prefdata.corruptions]
        flipfirst = myplug:FLIP_FIRST
    '''))
    code = textwrap.dedent('''
        from reward_learning.methods import METHODS, parse_method
        from prefdata.teachers import CORRUPTIONS, parse_teacher
        print(sorted(METHODS), sorted(CORRUPTIONS))
        print(type(parse_method("halve")).__name__, parse_teacher("flipfirst,eps=0.25").eps_noise)
    ''')
    r = run_py(code, root, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "'halve'" in r.stdout and "'flipfirst'" in r.stdout and "Halve 0.25" in r.stdout
    # through the console scripts: a dataset labelled by the plug-in teacher, a run of the plug-in learner
    script = textwrap.dedent('''
        import sys
        from prefdata.cli import main
        sys.exit(main(["generate", "--env", "synthetic", "--n", "40", "--teacher", "flipfirst,eps=0.5",
                       "--out", "d.h5", "--json"]))
    ''')
    r = run_py(script, root, tmp_path)
    assert r.returncode == 0, r.stderr
    r = run_py("import sys; from reward_learning.cli import main; sys.exit(main(['d.h5', '--method', 'halve', "
               "'--out', 'run', '--hidden', '8', '--layers', '1', '--epochs', '1']))", root, tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "run" / "config.json").exists()


@pytest.mark.parametrize("entry, message", [
    ("[reward_learning.methods]\nbroken = myplug:DOES_NOT_EXIST\n",
     "reward learner 'broken' (myplug:DOES_NOT_EXIST, from myplug) does not load"),
    ("[reward_learning.methods]\nnotone = myplug:NOT_A_METHOD\n", "reward learner 'notone' is 42, not a subclass"),
    ("[reward_learning.methods]\nmisnamed = myplug:Misnamed\n", "its class Misnamed is named 'other'"),
    ("[reward_learning.methods]\ngce = myplug:Halve\n", "two plug-ins are named 'gce'"),
])
def test_a_bad_plug_in_is_one_line_naming_it(tmp_path, entry, message):
    (tmp_path / "site").mkdir()
    root = distribution(tmp_path / "site", "myplug", entry)
    r = run_py("import sys; from prefdata.cli import main; sys.exit(main(['generate', '--env', 'synthetic', '--n', "
               "'20', '--out', 'd.h5', '--json']))", tmp_path, tmp_path)
    assert r.returncode == 0, r.stderr
    name = entry.split("\n")[1].split(" = ")[0]
    code = ("import sys\nfrom reward_learning.cli import main\n"
            f"sys.exit(main(['d.h5', '--method', {name!r}, '--out', 'run']))")
    r = run_py(code, root, tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert message in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


METRIC_PLUGIN = textwrap.dedent('''
    import numpy as np
    from eval.registry import Metric


    def _top_half(inputs):
        """Spearman-free check: the share of the better half of held-out episodes the model also ranks
        in its better half."""
        n = len(inputs.true_return) // 2
        top_true = set(np.argsort(-inputs.true_return)[:n])
        top_pred = set(np.argsort(-inputs.pred_return)[:n])
        return len(top_true & top_pred) / max(n, 1)


    TOP_HALF = Metric("top_half", "share of the better half of held-out episodes ranked in the better half",
                      "top half", True, "episodes", compute=_top_half)
    NO_FUNCTION = Metric("no_function", "x", "x", True, "episodes")
''')


def test_a_metric_is_one_declaration_that_reward_eval_and_compare_read(tmp_path):
    (tmp_path / "site").mkdir()
    root = distribution(tmp_path / "site", "mymetric", "[eval.metrics]\ntop_half = mymetric:TOP_HALF\n",
                        METRIC_PLUGIN)
    setup = textwrap.dedent('''
        from prefdata.cli import main as prefdata
        from reward_learning.cli import main as train
        assert prefdata(["generate", "--env", "synthetic", "--n", "80", "--heldout", "10", "--out", "d.h5", "--json"]) == 0
        for out, seed in (("a", "0"), ("b", "1")):
            assert train(["d.h5", "--out", out, "--hidden", "8", "--layers", "1", "--epochs", "1", "--seed", seed]) == 0
    ''')
    r = run_py(setup, root, tmp_path)
    assert r.returncode == 0, r.stderr
    import json

    probe = textwrap.dedent('''
        import contextlib, io, json, sys
        from eval.cli import main
        out = {}
        for name, argv in (("json", ["a", "--dataset", "d.h5", "--json"]), ("text", ["a", "--dataset", "d.h5"]),
                           ("compare", ["compare", "a", "b", "--json"])):
            buffer = io.StringIO()
            with contextlib.redirect_stdout(buffer):
                assert main(argv) == 0
            out[name] = buffer.getvalue()
        print(json.dumps(out))
    ''')
    r = run_py(probe, root, tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert 0.0 <= json.loads(out["json"])["top_half"] <= 1.0 and "top_half" in out["text"]
    groups = json.loads(out["compare"])["groups"]
    assert groups and all("top_half" in g["metrics"] for g in groups)
    # without the plug-in installed the same evaluation has no such key: nothing of it lives here
    r = run_py("import sys; from eval.cli import main; sys.exit(main(['a', '--dataset', 'd.h5', '--json']))",
               tmp_path / "nothing", tmp_path)
    assert r.returncode == 0 and "top_half" not in json.loads(r.stdout)


@pytest.mark.parametrize("entry, message", [
    ("bad = mymetric:NO_FUNCTION", "metric plug-in 'bad': no_function needs a compute function and a source among "
                                   "episodes, pairs, labels"),
    ("broken = mymetric:DOES_NOT_EXIST", "metric plug-in 'broken' (mymetric:DOES_NOT_EXIST, from mymetric) does not "
                                         "load: AttributeError"),
    ("builtin = mymetric:TOP_HALF", "eval.metrics: two plug-ins are named 'builtin'"),
])
def test_a_bad_metric_plug_in_is_refused_naming_it(tmp_path, entry, message):
    """Metrics load through the registry every plug-in kind shares: the same refusals, naming the entry."""
    (tmp_path / "site").mkdir()
    root = distribution(tmp_path / "site", "mymetric", f"[eval.metrics]\n{entry}\n", METRIC_PLUGIN)
    code = ("from prefdata.common.errors import PrefDataError\nfrom eval.registry import plugins\n"
            "try:\n    plugins()\nexcept PrefDataError as e:\n    print(e)")
    r = run_py(code, root, tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith(message), r.stdout
