"""How an online run's agent uses the learned reward (``pebble-finetune --agent-method``), one class per
method in one registry, as ``reward_learning.methods`` is for the reward model's learners (whose
registry ``--reward-method`` shares with ``reward-train``: the offline and the online reward updates
train through the same classes).

An agent method has two hooks into every SAC update of an online run: ``before_update`` (MRN's
meta-steps on the reward model) and ``batch`` (RUNE's exploration bonus on the sampled batch). The
run calls both on every update once labels exist; PEBBLE's own method leaves both alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prefdata.rl.buffer import Batch
from reward_learning.online.mrn import meta_every, online_meta_step
from reward_learning.online.rune import RuneSchedule, with_bonus

Run = Any
"""An online run (reward_learning.online.finetune.Finetune, which imports this module: typed loosely here so
that the two modules do not import each other)."""
FinetuneConfig = Any
"""Its settings (reward_learning.online.config.FinetuneConfig)."""


class AgentMethod:
    """PEBBLE: the agent is paid the learned reward as the buffer holds it."""

    name = "pebble"
    title = ""
    """What the curve's legend adds to the run's name."""

    def __init__(self, config: FinetuneConfig):
        self.config = config

    @classmethod
    def check(cls, config: FinetuneConfig) -> None:
        """Refuse settings of this method that cannot work (PrefDataError), before any work."""

    def before_update(self, run: Run) -> None:
        """Runs before each SAC update."""

    def batch(self, run: Run, batch: Batch) -> Batch:
        """The SAC batch as the agent sees it."""
        return batch


class Rune(AgentMethod):
    """RUNE (reward_learning.online.rune): the ensemble's disagreement on each sampled transition as a bonus,
    weighted by beta_0 (1 - rho)^t."""

    name = "rune"
    title = "RUNE"

    def __init__(self, config: FinetuneConfig):
        super().__init__(config)
        self.schedule = RuneSchedule(config.rune_beta0, config.rune_rho)

    @classmethod
    def check(cls, config: FinetuneConfig) -> None:
        RuneSchedule(config.rune_beta0, config.rune_rho)

    def batch(self, run: Run, batch: Batch) -> Batch:
        return with_bonus(batch, run.learned.ensemble, self.schedule.weight(run.step))


class Mrn(AgentMethod):
    """MRN (reward_learning.online.mrn): a bi-level meta-step on the reward model every ``meta_every`` steps
    once labels exist, while the feedback budget lasts (as the reference code)."""

    name = "mrn"
    title = "MRN"

    def due(self, run: Run) -> bool:
        every = self.config.meta_every or meta_every(run.spec.name)
        return run.step % every == 0 and len(run.store) > 0 and run.queries_used < self.config.feedback

    def before_update(self, run: Run) -> None:
        if not self.due(run):
            return
        c = self.config
        # seed kind 3 is MRN's meta-steps (1 and 2 are training and evaluation episodes)
        loss = online_meta_step(run.agent, run.learned, run.buffer, run.store, c.queries, run.sac_config.batch_size,
                                np.random.SeedSequence([c.seed, 3, run.step]))
        run.log(f"MRN meta-step: outer loss {loss:.4f}")


AGENT_METHODS: dict[str, type[AgentMethod]] = {cls.name: cls for cls in (AgentMethod, Rune, Mrn)}
"""Every agent method by its ``--agent-method`` name."""
