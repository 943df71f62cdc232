"""Every label the online run gathered, kept so the reward can be retrained on all of them and
written as a dataset of the project's format, so an online run can be replayed offline.

In the written file the pool holds the whole episodes the queries were cut from (true rewards,
Meta-world success), the held-out group holds evaluation episodes of the agent (no pair touches
them), and the attribute ``sessions`` records the step, thresholds and counts of each session.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format import PairTable, write_dataset
from prefdata.teachers import Annotator
from reward_learning.online.feedback import PoolPairLabels, SessionLabels
from reward_learning.online.replay import OnlineBuffer


class LabelStore:
    """The sessions so far, concatenated. seg_episode, seg_start: (2Q,) int64 over all queries
    (episodes of the replay buffer); pairs: answered pairs with ``seg`` into those segments."""

    def __init__(self, H: int):
        self.H = H
        self.seg_episode = np.zeros(0, np.int64)
        self.seg_start = np.zeros(0, np.int64)
        self.pairs = PairTable(seg=np.zeros((0, 2)), label=np.zeros((0, 2)), oracle_label=np.zeros((0, 2)),
                               corrupted=np.zeros(0), annotator=np.zeros(0))
        self.sessions: list[dict] = []

    def __len__(self) -> int:
        return len(self.pairs)

    @property
    def n_queries(self) -> int:
        return len(self.seg_episode) // 2

    def add(self, session: SessionLabels) -> None:
        offset = len(self.seg_episode)
        p, s = self.pairs, session.pairs
        self.pairs = PairTable(seg=np.concatenate([p.seg, s.seg + offset]),
                               label=np.concatenate([p.label, s.label]),
                               oracle_label=np.concatenate([p.oracle_label, s.oracle_label]),
                               corrupted=np.concatenate([p.corrupted, s.corrupted]),
                               annotator=np.concatenate([p.annotator, s.annotator]))
        self.seg_episode = np.concatenate([self.seg_episode, session.seg_episode])
        self.seg_start = np.concatenate([self.seg_start, session.seg_start])
        self.sessions.append({"step": session.step, "n_queries": session.n_queries,
                              "n_labels": len(s), "n_skipped": session.n_skipped,
                              "n_corrupted": int(s.corrupted.sum()), "thresholds": session.thresholds.to_dict()})

    def pair_starts(self, buffer: OnlineBuffer) -> np.ndarray:
        """(N, 2) int64: the flat buffer step where each answered pair's two segments begin."""
        starts, _ = buffer.episode_bounds()
        first = starts[self.seg_episode] + self.seg_start  # (2Q,) one per queried segment
        return first[self.pairs.seg]

    def state(self) -> dict[str, np.ndarray]:
        p = self.pairs
        return {"seg_episode": self.seg_episode, "seg_start": self.seg_start, "seg": p.seg, "label": p.label,
                "oracle_label": p.oracle_label, "corrupted": p.corrupted, "annotator": p.annotator}

    def load_state(self, arrays: dict[str, np.ndarray], sessions: list[dict]) -> None:
        self.seg_episode = np.asarray(arrays["seg_episode"], np.int64)
        self.seg_start = np.asarray(arrays["seg_start"], np.int64)
        self.pairs = PairTable(seg=arrays["seg"], label=arrays["label"], oracle_label=arrays["oracle_label"],
                               corrupted=arrays["corrupted"], annotator=arrays["annotator"])
        self.sessions = list(sessions)

    def write(self, path: str | os.PathLike, buffer: OnlineBuffer, heldout: EpisodeSet | None,
              annotator: Annotator, attrs: dict, with_success: bool = False, force: bool = False) -> Path:
        """Write the labels as a dataset. ``attrs`` must hold env, env_id, domain, obs_keys,
        episode_length, seed and command; the teacher and per-session facts are added here."""
        if self.n_queries == 0:
            raise PrefDataError("no feedback session has run yet: there are no labels to write")
        touched, pool_episode = np.unique(self.seg_episode, return_inverse=True)
        pool = buffer.episodes(touched, "pebble-agent", with_success)
        last = self.sessions[-1]["thresholds"]
        full = {
            **attrs,
            "segment_length": self.H, "teacher": annotator.name,
            "annotators": [{"id": 0, "name": annotator.name, "params": annotator.params.to_dict(),
                            "thresholds": last}],
            "crowd_mode": "split", "n_queries": self.n_queries,
            "n_skipped": int(sum(s["n_skipped"] for s in self.sessions)),
            "mean_return": last["mean_return"], "mean_return_source": last["mean_return_source"],
            "sessions": self.sessions,
        }
        return write_dataset(path, pool, heldout, pool_episode.astype(np.int64), self.seg_start, self.pairs, full,
                             force=force)


class PoolPairStore:
    """The answered queries of an agent segment against a pool segment (``pool_queries``), over all
    sessions: agent_episode, agent_start (K,) int64 (replay-buffer episodes), pool_step (K,) int64,
    label, oracle_label (K, 2), corrupted (K,) bool; ``asked``: queries asked in all."""

    FIELDS = ("agent_episode", "agent_start", "pool_step", "label", "oracle_label", "corrupted")

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {
            "agent_episode": np.zeros(0, np.int64), "agent_start": np.zeros(0, np.int64),
            "pool_step": np.zeros(0, np.int64), "label": np.zeros((0, 2), np.float32),
            "oracle_label": np.zeros((0, 2), np.float32), "corrupted": np.zeros(0, bool)}
        self.asked = 0

    def __len__(self) -> int:
        return len(self.arrays["label"])

    def add(self, session: PoolPairLabels) -> None:
        k = session.answered
        new = {"agent_episode": session.agent_episode[k], "agent_start": session.agent_start[k],
               "pool_step": session.pool_step[k], "label": session.label, "oracle_label": session.oracle_label,
               "corrupted": session.corrupted}
        self.arrays = {f: np.concatenate([self.arrays[f], np.asarray(new[f], self.arrays[f].dtype)]) for f in self.FIELDS}
        self.asked += len(session.agent_episode)

    def pair_starts(self, buffer: OnlineBuffer, pool_offset: int) -> np.ndarray:
        """(K, 2) int64 flat steps of each pair's two segments: the agent's in the buffer, the pool's
        at ``pool_offset`` + its pool step (the pool laid after the buffer's steps)."""
        starts, _ = buffer.episode_bounds()
        a = self.arrays
        return np.stack([starts[a["agent_episode"]] + a["agent_start"], pool_offset + a["pool_step"]], axis=1)

    def state(self) -> dict[str, np.ndarray]:
        return {**self.arrays, "asked": np.array([self.asked], np.int64)}

    def load_state(self, arrays: dict[str, np.ndarray]) -> None:
        self.arrays = {f: np.asarray(arrays[f], self.arrays[f].dtype) for f in self.FIELDS}
        self.asked = int(np.asarray(arrays["asked"])[0])
