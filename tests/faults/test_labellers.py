"""Many labellers at once, the short version of ``tests/faults/labellers.py``: a labelling server
answering and undoing while three tabs answer on a second, on loopback; no answer lost or duplicated,
collect and agreement equal to a serial replay, a server killed -9 mid-load restarts holding every
answer it acknowledged."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import labellers  # noqa: E402

pytestmark = pytest.mark.slow


def test_concurrent_labellers_lose_and_duplicate_nothing():
    report = labellers.campaign(servers=1, tabs=3, actions=8, seed=1, progress=False)
    assert report["problems"] == [], report
    assert report["requests"] == 2 * (1 + 3) * 8 and report["kill"]["acknowledged_before_kill"] > 0
