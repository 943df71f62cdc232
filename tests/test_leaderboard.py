"""docs/leaderboard.md is what its command writes from the committed logs, byte for byte."""

from bench.reports.leaderboard import ROOT, main


def test_the_committed_leaderboard_regenerates_byte_for_byte(tmp_path):
    assert main(["--out", str(tmp_path / "leaderboard.md")]) == 0
    assert (tmp_path / "leaderboard.md").read_bytes() == (ROOT / "docs" / "leaderboard.md").read_bytes()
