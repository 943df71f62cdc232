"""The fine-tuning comparison's grids (docs/pebble.md, "Starting from the offline agent") spend the
label budgets they state before they run: each fine-tuned cell asks 100 online labels on top of its
dataset's 500, each from-scratch PEBBLE cell 700, and both arms learn a 3 x 256 reward. A schedule
whose last sessions fall past the run's end would compare 590 labels with 700 without saying so."""

from pathlib import Path

import pytest

from bench.grid import read_grid
from reward_learning.online.config import current_names
from reward_learning.online.finetune import FinetuneConfig

GRIDS = Path(__file__).resolve().parents[1] / "datasets" / "grids"


def _configs(name, tmp_path):
    grid = read_grid(GRIDS / name, out=tmp_path / "out")
    for cell in grid.cells:
        online = current_names(cell.config["online"])
        reward = "offline-run" if cell.config["offline"] is not None else None
        yield cell, FinetuneConfig(**{**online, "sac_hidden": online.get("sac_hidden") and tuple(online["sac_hidden"])},
                                   env=cell.dataset.pool.env, reward=reward)


@pytest.mark.parametrize("task", ["walker", "cheetah"])
def test_fine_tuned_and_from_scratch_cells_spend_the_stated_labels(task, tmp_path):
    tuned = list(_configs(f"finetune-iql-{task}.toml", tmp_path))
    assert len(tuned) == 10
    for cell, fc in tuned:
        assert fc.labels_that_fit() == fc.feedback == 100 and cell.dataset.pool.n == 500  # 600 in all
        assert (cell.config["offline"]["hidden"], cell.config["offline"]["layers"]) == (256, 3)
    scratch = [(cell, fc) for cell, fc in _configs(f"online-baselines-256-{task}.toml", tmp_path) if fc.baseline == "none"]
    assert len(scratch) == 5
    for _, fc in scratch:
        assert fc.labels_that_fit() == fc.feedback == 700 and (fc.reward_hidden, fc.reward_layers) == (256, 3)
    assert {c.config["online"]["seed"] for c, _ in tuned} == {c.config["online"]["seed"] for c, _ in scratch}
