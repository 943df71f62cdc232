"""kill -9 at random moments, the short version of ``tests/faults/kills.py``: a dataset writer and a
reward run, one seeded kill each; what a kill leaves is never readable as finished, and the resume
ends exactly as the uninterrupted run. (A sweep whose driver is killed mid-grid and resumed:
tests/test_sweep.py; every command, 20 kills each, Ray included: the long version.)"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import kills  # noqa: E402

pytestmark = pytest.mark.slow


def test_killed_commands_resume_to_the_uninterrupted_result():
    report = kills.campaign(kills=1, seed=0, names=["generate", "reward-train"], progress=False)
    for name, r in report.items():
        assert all(not row["problems"] for row in r["rows"]), (name, r["rows"])
    assert sum(r["kills"] for r in report.values()) >= 1  # a kill landed while a command ran
