"""The run pattern every training command shares (prefdata.rl.run), on a toy command without a
simulator: when it evaluates and checkpoints, a pause and resume equal to the uninterrupted run, and
the refusals on reopening a folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from prefdata.common.checkpoint import load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.rl.run import TrainingRun


class Toy(TrainingRun):
    """A unit adds a random draw to a sum; an evaluation records the sum."""

    kind, files, note, checkpoint_version = "toy", ("config.json", "log.txt", "checkpoint.safetensors"), "rerun", 1
    log_file = "log.txt"

    def __init__(self, out, total=10, pause_after=None, seed=0):
        super().__init__(out, total=total, eval_every=4, checkpoint_every=3, pause_after=pause_after)
        self.seed, self.n, self.sum, self.evaluations = seed, 0, 0.0, []
        self.rng = np.random.default_rng(seed)

    @property
    def position(self):
        return self.n

    def advance(self):
        self.n += 1
        self.sum += float(self.rng.random())

    def evaluate(self):
        self.evaluations.append([self.n, self.sum])
        self.log(f"evaluation at {self.n}")

    def evaluated(self):
        return bool(self.evaluations) and self.evaluations[-1][0] == self.n

    def state(self):
        return {"n": self.n, "sum": self.sum, "evaluations": self.evaluations, "rng": self.rng.bit_generator.state}

    def restore(self, state, source):
        self.n, self.sum, self.evaluations = state["n"], state["sum"], state["evaluations"]
        self.rng.bit_generator.state = state["rng"]

    def checkpointed(self, state):
        self.log(f"checkpoint at {self.n}")

    def config_json(self):
        return {"identity": {"seed": self.seed}}

    def summarize(self):
        return {"done": True, "sum": self.sum, "evaluations": self.evaluations}


class InsideToy(Toy):
    """Evaluations before the unit they fall in, as pebble-finetune's."""

    evaluates_inside_units = True

    def advance(self):
        if self.evaluation_due():
            self.evaluate()
        super().advance()


def run(cls, out: Path, resume=False, **kw) -> dict:
    checkpoint = cls.open(out, {"seed": kw.get("seed", 0)}, resume=resume, force=False)
    return cls(out, **kw).execute(checkpoint)


def events(out: Path) -> list[str]:
    return [line.split(" ", 1)[1] for line in (out / "log.txt").read_text().splitlines()]


def test_evaluations_every_n_and_at_the_end_checkpoints_every_m_and_at_the_end(tmp_path):
    summary = run(Toy, tmp_path / "a")
    assert [n for n, _ in summary["evaluations"]] == [4, 8, 10]
    assert [e for e in events(tmp_path / "a") if e.startswith("checkpoint")] == [
        "checkpoint at 3", "checkpoint at 6", "checkpoint at 9", "checkpoint at 10"]
    assert not (tmp_path / "a" / "INCOMPLETE").exists()
    assert json.loads((tmp_path / "a" / "summary.json").read_text()) == summary
    assert load_state(tmp_path / "a" / "checkpoint.safetensors")["evaluations"] == summary["evaluations"]


def test_a_paused_and_resumed_run_equals_the_uninterrupted_one(tmp_path):
    whole = run(Toy, tmp_path / "whole")
    paused = run(Toy, tmp_path / "cut", pause_after=5)
    assert paused == {"done": False, "step": 5, "out": str(tmp_path / "cut")}
    assert (tmp_path / "cut" / "INCOMPLETE").exists() and not (tmp_path / "cut" / "summary.json").exists()
    assert events(tmp_path / "cut")[-2:] == ["checkpoint at 5", "paused"]
    assert run(Toy, tmp_path / "cut", resume=True) == whole


def test_evaluations_inside_units_come_after_the_last_checkpoint(tmp_path):
    """The end's evaluation is not in the last checkpoint, so an extended run evaluates where the
    longer one does."""
    summary = run(InsideToy, tmp_path / "in")
    assert [n for n, _ in summary["evaluations"]] == [0, 4, 8, 10]
    assert [n for n, _ in load_state(tmp_path / "in" / "checkpoint.safetensors")["evaluations"]] == [0, 4, 8]
    longer = run(InsideToy, tmp_path / "longer", total=14)
    assert run(InsideToy, tmp_path / "in", resume=True, total=14) == longer


def test_reopening_refuses_other_settings_and_other_checkpoints_and_changes_nothing(tmp_path):
    out = tmp_path / "r"
    run(Toy, out)
    with pytest.raises(PrefDataError, match="already exists; pass --resume"):
        run(Toy, out)
    with pytest.raises(PrefDataError, match=r"another configuration \(seed differ\)"):
        run(Toy, out, resume=True, seed=1)
    state = load_state(out / "checkpoint.safetensors")
    save_state(out / "checkpoint.safetensors", {**state, "version": 7})
    with pytest.raises(PrefDataError, match="checkpoint version 7, this one reads 1"):
        run(Toy, out, resume=True)
    assert (out / "summary.json").exists() and not (out / "INCOMPLETE").exists()  # the finished run stays finished
    save_state(out / "checkpoint.safetensors", {**state, "wall_s": "long"})
    with pytest.raises(PrefDataError, match="wall_s is str"):
        run(Toy, out, resume=True)
