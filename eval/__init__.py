"""eval: how good a learned reward is, on data it never trained on.

``eval.evaluate(run_dir, dataset_path)`` returns every metric as a dict (see ``eval.evaluation``);
``eval.compare_results(results)`` aggregates results over seeds (see ``eval.compare``); the command
line is ``reward-eval`` (``python -m eval.cli``). Online PEBBLE fine-tuning lives in
``reward_learning.online``; grids and their reports in ``bench``.

The five names are imported on first use, so that ``python -m bench.reports.robustness`` and the
other tools that need neither PyTorch nor the evaluation do not import them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prefdata.common.lazy import lazy_names
from prefdata.common.moved import announce_moves

if TYPE_CHECKING:
    from eval.compare import compare_results
    from eval.config import CompareConfig, EvalConfig
    from eval.evaluation import evaluate, evaluate_model

__all__ = ["CompareConfig", "EvalConfig", "compare_results", "evaluate", "evaluate_model"]
_HOME = {"CompareConfig": "eval.config", "compare_results": "eval.compare", "EvalConfig": "eval.config",
         "evaluate": "eval.evaluation", "evaluate_model": "eval.evaluation"}

__getattr__ = lazy_names(__name__, _HOME)

MOVED = {"eval.online": "reward_learning.online", "eval.sweep.robustness_report": "bench.reports.robustness",
         "eval.sweep.online_report": "bench.reports.online", "eval.sweep.report": "bench.reports.sweep",
         "eval.sweep.robustness": "bench.cells.robustness", "eval.sweep.online": "bench.cells.online",
         "eval.sweep.cell": "bench.cells.default", "eval.sweep": "bench", "eval.aggregate": "eval.stats"}
"""Modules that lived in ``eval`` before online fine-tuning and the grids got homes of their own."""
announce_moves(MOVED)
