"""The collection order conftest.py sets: the long files it names exist and come first, in its order;
every other test keeps its place, and each file's tests stay together in their own order."""

from pathlib import Path
from types import SimpleNamespace

from conftest import LONG_FIRST, pytest_collection_modifyitems

ROOT = Path(__file__).resolve().parents[1]


def test_every_long_file_named_exists():
    missing = [name for name in LONG_FIRST if not (ROOT / name).is_file()]
    assert not missing, f"conftest.LONG_FIRST names files that are gone: {missing}"


def test_the_long_files_come_first_and_the_rest_keep_their_order():
    ids = ["tests/faults/test_a.py::x", "tests/test_b.py::y", f"{LONG_FIRST[1]}::p", f"{LONG_FIRST[1]}::q",
           "tests/test_c.py::z", f"{LONG_FIRST[0]}::r", "tests/test_b.py::w"]
    items = [SimpleNamespace(nodeid=i) for i in ids]
    pytest_collection_modifyitems(None, items)
    assert [i.nodeid for i in items] == [f"{LONG_FIRST[0]}::r", f"{LONG_FIRST[1]}::p", f"{LONG_FIRST[1]}::q",
                                         "tests/faults/test_a.py::x", "tests/test_b.py::y", "tests/test_c.py::z",
                                         "tests/test_b.py::w"]


def test_the_slow_tiers_command_keeps_this_order():
    """xdist's default reorders loadfile's files by their test count, which would undo the order."""
    for name in ("README.md", ".ci/run"):
        slow = [line for line in (ROOT / name).read_text().splitlines() if "pytest" in line and "-m slow" in line]
        assert slow and all("--no-loadscope-reorder" in line for line in slow), name
