"""eval: how good a learned reward is, on data it never trained on.

``eval.evaluate(run_dir, dataset_path)`` returns every metric as a dict (see ``eval.evaluation``);
``eval.compare_results(results)`` aggregates results over seeds (see ``eval.compare``); the command
line is ``reward-eval`` (``python -m eval.cli``). Online PEBBLE fine-tuning lives in ``eval.online``.
"""

from eval.compare import CompareConfig, compare_results
from eval.evaluation import EvalConfig, evaluate, evaluate_model

__all__ = ["CompareConfig", "EvalConfig", "compare_results", "evaluate", "evaluate_model"]
