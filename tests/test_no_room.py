"""Writes the file system refuses, as a user meets them: a disk that fills during `generate` (here
a file-size limit, which is what a full disk looks like to the process), a name longer than the file
system allows, an output folder that cannot be created. Each is one line, no traceback, no crash, no
temporary left, nothing changed."""

import resource
import subprocess
import sys

import pytest


def sh(*cmd, cwd, limit_bytes=None):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True,
                          preexec_fn=limit if limit_bytes else None)


@pytest.mark.parametrize("limit", [4096, 200_000])  # the first write, and one in the middle of the arrays
def test_generate_on_a_full_disk_is_one_line_exit_1_and_leaves_nothing(tmp_path, limit):
    (tmp_path / "old.h5").write_bytes(b"the file that was there")
    r = sh("prefdata", "generate", "--env", "synthetic", "--n", "2000", "--out", "old.h5", "--force", cwd=tmp_path,
           limit_bytes=limit)
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "no room to write" in r.stderr and "File too large" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.h5"]  # no temporary
    assert (tmp_path / "old.h5").read_bytes() == b"the file that was there"


def test_a_write_refused_elsewhere_for_lack_of_room_is_one_line_exit_1(tmp_path):
    """Not only datasets: any write of a command that fills the disk (here reward-train's run folder)."""
    r = sh("prefdata", "generate", "--env", "synthetic", "--n", "100", "--out", "d.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = sh("reward-train", "d.h5", "--out", "run", "--hidden", "256", "--layers", "3", "--epochs", "1", cwd=tmp_path,
           limit_bytes=100_000)
    assert r.returncode == 1, (r.returncode, r.stderr)
    errors = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "no room to write" in errors[0] and "Traceback" not in r.stderr
    run = tmp_path / "run"
    assert not list(run.glob(".*.tmp")) and not (run / "weights.safetensors").exists()


def test_too_long_names_are_refused_in_one_line(tmp_path):
    long = "a" * 300 + ".h5"
    for cmd in (("prefdata", "info", long), ("prefdata", "validate", long),
                ("prefdata", "generate", "--env", "synthetic", "--out", long),
                ("reward-train", long, "--out", "run"), ("reward-eval", "run", "--dataset", long)):
        r = sh(*cmd, cwd=tmp_path)
        assert r.returncode == 2, (cmd, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, (cmd, r.stderr)
    assert list(tmp_path.iterdir()) == []


def test_an_output_folder_that_cannot_be_created_is_one_line(tmp_path):
    for cmd in (("prefdata", "generate", "--env", "synthetic", "--out", "/proc/nope/x.h5"),
                ("reward-train", "d.h5", "--out", "/proc/nope/run")):
        r = sh(*cmd, cwd=tmp_path)
        assert r.returncode == 2, (cmd, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, (cmd, r.stderr)


def test_a_closed_pipe_is_still_a_clean_exit(tmp_path):
    """The OSError clause for full disks must leave the broken-pipe case as it was."""
    r = sh("prefdata", "generate", "--env", "synthetic", "--n", "50", "--out", "d.h5", cwd=tmp_path)
    assert r.returncode == 0
    p = subprocess.run(f"{sys.executable} -m prefdata.cli info d.h5 --attrs | head -c 10", shell=True, cwd=tmp_path,
                       capture_output=True, text=True)
    assert "Traceback" not in p.stderr
