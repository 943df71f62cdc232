"""A disk that fills during the write, the short version of ``tests/faults/full_disk.py``: a dataset
writer and a reward run (the long version has every writer; the sweep's lock:
tests/test_sweep.py), each on a small file system (a tmpfs where the
machine lets one be mounted, else a file-size limit) with half the room its output needs: one line
naming the full disk, the previous output intact, nothing half-written, and the run folder resumed
once there is room ends exactly as the run with room."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import full_disk  # noqa: E402

pytestmark = pytest.mark.slow


def test_the_writers_survive_a_disk_that_fills_during_the_write():
    names = ["generate", "reward-train"]
    report = full_disk.campaign(fills=1, names=names, progress=False, empty=False)  # (a full disk: tests/test_no_room.py)
    assert sorted(report) == sorted(names)
    for name, r in report.items():
        assert r["fills_that_failed_the_write"] == r["fills"] == 1, (name, r["rows"])
        assert r["survived"] == r["fills"], (name, [row for row in r["rows"] if row["problems"]])
