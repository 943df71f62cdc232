"""SAC and IQL written plainly: every loss as the papers and their reference implementations write
it, differentiated by autograd and stepped by ``torch.optim.Adam``, one optimiser per loss.

The agents (``prefdata.rl.agent``, ``prefdata.rl.iql``) compute the same updates with gradients
written out, stacked critics and PyTorch's fused kernels. A reference starts from a copy of an
agent (weights, temperature, noise generator, update count) and ``update(batch)`` takes the step the
agent's ``update(batch)`` takes, drawing the same noise in the same order, so the two can be run
side by side and compared parameter for parameter (tests/test_sac.py, tests/test_iql.py, and
tests/test_ops.py with every private kernel replaced by its public form). Too slow to train with.
"""

from __future__ import annotations

import copy
import math

import torch
from torch.nn import functional as F

from prefdata.rl.agent import SACAgent
from prefdata.rl.buffer import Batch
from prefdata.rl.iql import LOG_STD_MAX, LOG_STD_MIN, IQLAgent


class ReferenceSAC:
    """SAC on a copy of ``agent`` (``self.agent``): the two critics' mean squared errors to the soft
    TD target, the actor's ``alpha * log pi - min(Q1, Q2)`` and the temperature's
    ``alpha * (-log pi - target_entropy)``, each with its own Adam (``critic_opt``, ``actor_opt``,
    ``alpha_opt``)."""

    def __init__(self, agent: SACAgent):
        self.agent = copy.deepcopy(agent)
        c = self.agent.config
        self.critic_opt = torch.optim.Adam(self.agent.critic.parameters(), lr=c.critic_lr)
        self.actor_opt = torch.optim.Adam(self.agent.actor.parameters(), lr=c.actor_lr)
        self.alpha_opt = torch.optim.Adam([self.agent.log_alpha], lr=c.alpha_lr)

    def update(self, batch: Batch) -> None:
        """The critics' step, the actor's and temperature's (every ``actor_update_every``), the
        targets' Polyak step (every ``target_update_every``)."""
        ref, c = self.agent, self.agent.config
        with torch.no_grad():
            next_act, next_logp = ref.actor.sample(batch.next_obs, ref.generator)
            t1, t2 = ref.critic_target(batch.next_obs, next_act)
            target = batch.reward + batch.not_done * c.gamma * (torch.min(t1, t2) - ref.alpha * next_logp)
        q1, q2 = ref.critic(batch.obs, batch.act)
        self.critic_opt.zero_grad()
        (F.mse_loss(q1, target) + F.mse_loss(q2, target)).backward()
        self.critic_opt.step()
        if ref.n_updates % c.actor_update_every == 0:
            act, logp = ref.actor.sample(batch.obs, ref.generator)
            a1, a2 = ref.critic(batch.obs, act)
            self.actor_opt.zero_grad()
            (ref.alpha.detach() * logp - torch.min(a1, a2)).mean().backward()
            self.actor_opt.step()
            self.alpha_opt.zero_grad()
            (ref.alpha * (-logp.detach() - ref.target_entropy)).mean().backward()
            self.alpha_opt.step()
        if ref.n_updates % c.target_update_every == 0:
            with torch.no_grad():
                for p, tp in zip(ref.critic.parameters(), ref.critic_target.parameters()):
                    tp.lerp_(p, c.tau)
        ref.n_updates += 1


class ReferenceIQL:
    """IQL on a copy of ``agent`` (``self.agent``): the value network's expectile regression on the
    target critics, the critics' mean squared error to ``r + gamma * V(s')``, the Polyak step of the
    targets, and the actor's advantage-weighted Gaussian log-likelihood with its learning rate on the
    cosine schedule; each network with its own Adam (``value_opt``, ``critic_opt``, ``actor_opt``)."""

    def __init__(self, agent: IQLAgent):
        self.agent = copy.deepcopy(agent)
        a, lr = self.agent, agent.config.lr
        self.value_opt = torch.optim.Adam(a.value.parameters(), lr=lr)
        self.critic_opt = torch.optim.Adam(a.critic.parameters(), lr=lr)
        self.actor_opt = torch.optim.Adam([*a.actor.parameters(), a.log_std], lr=lr)

    def update(self, batch: Batch) -> None:
        """Value, critics, targets, then the actor, in the agent's order."""
        ref, c = self.agent, self.agent.config
        sa =  torch.cat([batch.obs, batch.act], -1)
        with torch.no_grad():
            target_q = ref.critic_target.stacked(sa).amin(0)
            next_v = ref.value.stacked(batch.next_obs)[0]
        v = ref.value.stacked(batch.obs)[0]
        adv = target_q - v
        weight = torch.abs(c.expectile - (adv < 0).float())
        self.value_opt.zero_grad()
        (weight * adv**2).mean().backward()
        self.value_opt.step()
        y = batch.reward + batch.not_done * c.gamma * next_v
        q1, q2 = ref.critic.stacked(sa)
        self.critic_opt.zero_grad()
        ((F.mse_loss(q1, y) + F.mse_loss(q2, y)) / 2).backward()
        self.critic_opt.step()
        with torch.no_grad():
            for p, tp in zip(ref.critic.parameters(), ref.critic_target.parameters()):
                tp.lerp_(p, c.tau)
        w = torch.exp(c.temperature * adv.detach()).clamp(max=c.max_weight)
        mean = torch.tanh(ref.actor(batch.obs))
        dist = torch.distributions.Normal(mean, ref.log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp())
        for group in self.actor_opt.param_groups:
            group["lr"] = 0.5 * c.lr * (1 + math.cos(math.pi * min(ref.n_updates, c.total_steps) / c.total_steps))
        self.actor_opt.zero_grad()
        (w * -dist.log_prob(batch.act).sum(-1, keepdim=True)).mean().backward()
        self.actor_opt.step()
        ref.n_updates += 1
