"""The one grammar of option strings (prefdata.common.spec): the split into a name and key=value
items, and the one value parser every spec's numbers go through."""

import math

import pytest

from prefdata.common.errors import PrefDataError
from prefdata.common.spec import parse_spec, value
from prefdata.teachers import parse_teacher
from reward_learning.methods import parse_method
from reward_learning.mixup import parse_mixup


def test_a_spec_splits_into_one_name_and_items_in_order():
    spec = parse_spec(" gce , q=0.7 ,x = y", "method", "'gce'")
    assert spec.name == "gce" and list(spec.options.items()) == [("q", "0.7"), ("x", "y")]


@pytest.mark.parametrize("text, needle", [("", "empty spec"), ("a,,b", "empty item"), ("q=", "key=value"),
                                          ("=1", "key=value"), ("q=1,q=2", "given twice"), ("a,b", "more than one")])
def test_bad_splits_are_one_line_errors(text, needle):
    with pytest.raises(PrefDataError, match=needle):
        parse_spec(text, "method", "'gce'")


def test_value_converts_checks_bounds_and_words():
    assert value("w", "k", "0.25", low=0.0, high=1.0) == 0.25
    assert value("w", "k", "3", int, low=1) == 3 and isinstance(value("w", "k", "3", int), int)
    assert value("w", "k", "AUTO", words={"auto": None}) is None
    assert value("w", "k", "0", low=0.0) == 0.0


@pytest.mark.parametrize("text, kind, check, message", [
    ("x", float, {}, "w: k must be a number, got 'x'"),
    ("1.5", int, {}, "w: k must be an integer, got '1.5'"),
    ("nan", float, {}, "w: k must be a number, got 'nan'"),
    ("inf", float, {"low": 0.0}, "w: k must be a number, got 'inf'"),
    ("x", float, {"words": {"auto": None}}, "w: k must be a number or 'auto', got 'x'"),
    ("0", float, {"low": 0.0, "high": 1.0, "low_open": True}, "w: k must lie in (0, 1], got '0'"),
    ("1", float, {"low": 0.0, "high": 1.0, "high_open": True}, "w: k must lie in [0, 1), got '1'"),
    ("0", int, {"low": 1}, "w: k must be >= 1, got '0'"),
    ("2", float, {"high": 1.0}, "w: k must be <= 1, got '2'"),
])
def test_value_refusals_name_the_key_and_the_rule(text, kind, check, message):
    with pytest.raises(PrefDataError) as e:
        value("w", "k", text, kind, **check)
    assert str(e.value) == message


def test_every_spec_reads_its_numbers_through_the_one_parser():
    for bad, parse in (("gce,q=x", parse_method), ("beta=x", parse_mixup), ("beta=x", parse_teacher),
                       ("surf,mu=x", parse_method)):
        with pytest.raises(PrefDataError, match="must be (a number|an integer)"):
            parse(bad)
    assert math.isinf(parse_teacher("beta=inf").beta) and parse_mixup("beta=auto").beta is None
    assert parse_method("forward,eps=auto").auto and parse_method("forward,eps=0.1").eps == 0.1
