"""reward-bench's suites are parts of the committed grids: every part parses with any learner, holds
the teachers and seeds it names, and its committed log has a cell of every baseline for each."""

import pytest

from bench.suite import ROOT, SUITES, part_grid
from eval.results_log import done_records


@pytest.mark.parametrize("name", list(SUITES))
def test_each_suite_part_is_a_subset_of_its_committed_grid_and_log(name, tmp_path):
    for part in SUITES[name].parts:
        grid, _ = part_grid(part, "gce,q=0.5", None, tmp_path)
        assert len(grid.cells) == len(part.teachers) * len(part.seeds)
        assert {c.axes["learner"] for c in grid.cells} == {"gce,q=0.5"}
        if part.running and not (ROOT / part.log).is_file():
            continue  # a grid still running: no baseline is promised yet
        committed = [r for _, r in done_records([ROOT / part.log], None)]
        for teacher in part.teachers:
            if part.running:  # what it has so far lies inside the part
                assert {r["axes"]["seed"] for r in committed if r["axes"]["teacher"] == teacher} <= set(part.seeds)
                continue
            seeds = {r["axes"]["seed"] for r in committed if r["axes"]["teacher"] == teacher}
            assert set(part.seeds) <= seeds, (part.grid, teacher)
