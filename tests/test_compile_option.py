"""``--compile`` on the three training commands (train-policy, pebble-finetune, reward-eval policy):
off by default, and an eager run's identity, config and sweep-cell key are what they were before the
option existed (so run folders and committed cells written before it resume and match); on, it is
part of the identity, so a compiled run never resumes eagerly. The compiled runs themselves are in
the slow tier (tests/test_policy_check.py)."""

import pytest

from bench.cells import online as online_cell
from eval.policy import PolicyCheckConfig, policy_settings
from prefdata.common.errors import PrefDataError
from prefdata.train_policy import TrainPolicyConfig, resolved_config
from reward_learning.online.config import FinetuneConfig


def test_eager_identities_have_no_compile_key_and_compiled_ones_do():
    assert "compile" not in PolicyCheckConfig(dataset="d.h5", reward="true").identity()
    assert PolicyCheckConfig(dataset="d.h5", reward="true", compile=True).identity()["compile"] is True
    assert "compile" not in resolved_config(TrainPolicyConfig())
    assert resolved_config(TrainPolicyConfig(compile=True))["compile"] is True
    assert "compile" not in FinetuneConfig().identity()
    assert FinetuneConfig(compile=True).identity()["compile"] is True


def test_grid_settings_hold_compile_only_when_set():
    assert "compile" not in policy_settings({})
    assert "compile" not in policy_settings({"compile": False})
    assert policy_settings({"compile": True})["compile"] is True
    with pytest.raises(PrefDataError, match="compile must be true or false"):
        policy_settings({"compile": "yes"})
    assert "compile" not in online_cell.resolve({"seed": 0})["online"]
    assert online_cell.resolve({"seed": 0, "compile": True})["online"]["compile"] is True


def test_the_commands_offer_compile():
    import argparse

    from eval.policy import build_parser
    from prefdata.train_policy import register
    from reward_learning.online.cli import build_parser as finetune_parser

    sub = argparse.ArgumentParser().add_subparsers()
    register(sub)
    for parser in (build_parser(), sub.choices["train-policy"], finetune_parser()):
        assert "--compile" in parser.format_help()
