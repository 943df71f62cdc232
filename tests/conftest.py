import numpy as np
import pytest

from prefdata.generate import GenerateConfig, generate
from prefdata.synthetic import SyntheticSource
from prefdata.teachers import Annotator, parse_teacher

LONG_FIRST = ("tests/test_reward_bench.py", "tests/test_policy_check.py", "tests/test_pebble_run.py",
              "tests/test_methods.py", "tests/test_sweep.py", "tests/test_quickstart_bytes.py",
              "tests/test_sweep_online.py", "tests/test_sweep_engines.py", "tests/test_robustness_benchmark.py",
              "tests/test_examples.py", "tests/faults/test_labellers.py", "tests/test_run_folders.py",
              "tests/test_wheel.py")
"""The test files that take longest (the slow tier's ``--durations`` on the 2-core AMD EPYC, longest
first). They are collected first, so that under ``--dist loadfile`` the workers start on them and the
short files fill the end, rather than one long file running alone while the other worker idles. Only
the order changes; a file not named keeps its place after them. pytest-xdist would otherwise reorder
the files by their number of tests, so the slow tier's command carries ``--no-loadscope-reorder``
(README, .ci/run): 440 s against 454 s with the default, one more test in the first run, on this
2-core machine on 2026-12-24."""


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))  # stable within a file


def make_dataset(path, teacher="mistake", n=200, seed=0, heldout=5, episodes=6, **source_kwargs):
    """A small synthetic dataset written with the public pipeline."""
    params = parse_teacher(teacher)
    config = GenerateConfig(n_pairs=n, annotators=[Annotator(params.name, params)], n_pool_episodes=episodes,
                            n_heldout=heldout, seed=seed)
    source = SyntheticSource(**({"episode_length": 60} | source_kwargs))
    return generate(source, config, path)


@pytest.fixture
def small_dataset(tmp_path):
    return make_dataset(tmp_path / "small.h5")


@pytest.fixture
def rng():
    return np.random.default_rng(0)


class Killed(Exception):
    """Raised in place of a kill, right after a run's checkpoint."""


def train_killed(path, config, out, epoch, monkeypatch) -> None:
    """Start ``reward_learning.train`` and kill it right after the checkpoint of ``epoch``, leaving the
    folder a killed run leaves."""
    from reward_learning import run as runs
    from reward_learning.trainer import train

    save = runs.save_checkpoint

    def save_then_die(out, checkpoint):
        save(out, checkpoint)
        if checkpoint["state"]["epoch"] == epoch:
            raise Killed

    with monkeypatch.context() as m:
        m.setattr(runs, "save_checkpoint", save_then_die)
        with pytest.raises(Killed):
            train(path, config, out)


WITHOUT_TORCH = """
import sys
from {module} import main
try:
    code = main({argv!r})
except SystemExit as e:
    code = e.code
print(code, 'torch' in sys.modules)
"""
"""A console script's ``main`` run in a fresh interpreter (``python -c``): prints its exit code and
whether PyTorch got imported, for the tests that refusals come before PyTorch."""
