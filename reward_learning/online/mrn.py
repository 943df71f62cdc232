"""MRN: Meta-Reward-Net's bi-level reward update (Liu et al., 2022; MCP paper Table 5).

Every meta-step the reward model is judged by what it does to the critic: a copy of the SAC critic
takes ONE differentiable step on the learned reward (the critic's TD loss on a replay batch, target
values from the target critics and the actor held fixed), and the updated critic's Q-values then
predict the preferences: for each labelled pair the logits are Q'(s_0, a_0) of the first step of
each segment, for both Q heads, scored by the soft cross-entropy against the labels (as the
reference code). The gradient of that outer loss flows through the inner step into the reward
model, which alone is updated (its own Adam); the agent's parameters, optimisers, targets and random
generator are left exactly as they were, and the regular SAC update follows on the relabelled buffer.

The inner step imitates the critic's Adam: it reads (never writes) the critic optimiser's moment
estimates and takes the step those moments and the new gradient give. The gradient flows through
the first moment; the second-moment denominator is treated as a constant, since the derivative of
sqrt(v) is unbounded where v is zero (units whose gradients are exactly zero).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch.func import functional_call
from torch.nn import functional as F

from prefdata.rl.agent import SACAgent
from prefdata.rl.buffer import Batch
from reward_learning.losses import soft_cross_entropy
from reward_learning.model import RewardEnsemble
from reward_learning.online.labels import LabelStore
from reward_learning.online.replay import OnlineBuffer
from reward_learning.online.reward_update import LearnedReward

META_EVERY_DEFAULT = 5000
"""Steps between meta-steps of every task not in META_EVERY (Table 5: 'Others')."""
META_EVERY = {"walker": 1000, "quadruped": 3000, "door-open": 10000, "sweep-into": 10000}
"""Table 5's meta-step frequency, keyed by task name."""


def meta_every(env: str) -> int:
    """The paper's steps between meta-steps for a task (Table 5)."""
    return META_EVERY.get(env, META_EVERY_DEFAULT)


def adam_step(params: Mapping[str, torch.Tensor], grads: tuple[torch.Tensor, ...],
              optimizer: torch.optim.Adam) -> dict[str, torch.Tensor]:
    """The parameters one Adam step of ``optimizer`` would give, as a differentiable function of
    ``grads`` (one per entry of ``params``, in order). The optimiser's state is only read."""
    group = optimizer.param_groups[0]
    lr, (b1, b2), eps = group["lr"], group["betas"], group["eps"]
    out = {}
    for (name, p), g in zip(params.items(), grads):
        state = optimizer.state.get(p, {})
        m = state.get("exp_avg", torch.zeros_like(p))
        v = state.get("exp_avg_sq", torch.zeros_like(p))
        t = int(state["step"]) + 1 if "step" in state else 1
        m_new = b1 * m + (1 - b1) * g
        v_new = b2 * v + (1 - b2) * g.detach() ** 2
        denom = (v_new / (1 - b2 ** t)).sqrt() + eps
        out[name] = p - lr * (m_new / (1 - b1 ** t)) / denom
    return out


def outer_loss(agent: SACAgent, ensemble: RewardEnsemble, batch: Batch, first_obs: torch.Tensor,
               first_act: torch.Tensor, label: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """The preference loss through a critic updated once on the learned reward.

    batch: replay transitions (obs (B, obs_dim), ...); first_obs: (N, 2, obs_dim) and first_act:
    (N, 2, act_dim) the first step of both segments of N labelled pairs; label: (N, 2). The loss
    is differentiable in the ensemble's parameters only (the agent's are constants here).
    """
    reward = ensemble.all_members(torch.cat([batch.obs, batch.act], dim=-1)).mean(0).unsqueeze(-1)  # (B, 1)
    with torch.no_grad():
        next_act, next_logp = agent.actor.sample(batch.next_obs, generator)
        tq1, tq2 = agent.critic_target(batch.next_obs, next_act)
        target_v = torch.min(tq1, tq2) - agent.alpha * next_logp
    target_q = reward + batch.not_done * agent.config.gamma * target_v
    # autograd.grad (never backward) so that no .grad lands on the agent's parameters
    params = dict(agent.critic.named_parameters())
    q1, q2 = agent.critic(batch.obs, batch.act)
    inner = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
    grads = torch.autograd.grad(inner, tuple(params.values()), create_graph=True)
    updated = adam_step(params, grads, agent.critic_opt)
    n = label.shape[0]
    q1_seg, q2_seg = functional_call(agent.critic, updated,
                                     (first_obs.reshape(2 * n, -1), first_act.reshape(2 * n, -1)))
    return soft_cross_entropy(q1_seg.reshape(n, 2), label) + soft_cross_entropy(q2_seg.reshape(n, 2), label)


def meta_update(agent: SACAgent, ensemble: RewardEnsemble, reward_optimizer: torch.optim.Optimizer, batch: Batch,
                first_obs: torch.Tensor, first_act: torch.Tensor, label: torch.Tensor,
                generator: torch.Generator) -> float:
    """One MRN outer step: the reward model's parameters move down the outer loss; nothing of the
    agent changes. Shapes as ``outer_loss``. Returns the outer loss before the step."""
    loss = outer_loss(agent, ensemble, batch, first_obs, first_act, label, generator)
    grads = torch.autograd.grad(loss, tuple(ensemble.parameters()))
    reward_optimizer.zero_grad(set_to_none=True)
    for p, g in zip(ensemble.parameters(), grads):
        p.grad = g
    reward_optimizer.step()
    reward_optimizer.zero_grad(set_to_none=True)
    return float(loss.detach())


def online_meta_step(agent: SACAgent, reward: LearnedReward, buffer: OnlineBuffer, store: LabelStore,
                     n_recent: int, batch_size: int, seed: np.random.SeedSequence) -> float:
    """A meta-step of an online run: the outer loss on the ``n_recent`` latest labels (the last
    session's queries, as the reference code) and a replay batch, one step of the reward's Adam
    (its state carried on in ``reward.optimizer_state``, shared with the feedback sessions' updates),
    then the whole buffer relabelled with the updated reward. ``seed`` fixes the batch and the actor's
    noise, so the step needs no state of its own in a checkpoint. Returns the outer loss."""
    starts, _ = buffer.episode_bounds()
    first = starts[store.seg_episode] + store.seg_start  # (2Q,) flat buffer step of each segment's start
    seg = first[store.pairs.seg[-n_recent:]]  # (N, 2)
    label = torch.from_numpy(store.pairs.label[-n_recent:])
    obs, act = buffer.transitions.obs, buffer.transitions.act
    batch_seed, noise_seed = seed.spawn(2)
    batch = buffer.sample(batch_size, np.random.default_rng(batch_seed))
    generator = torch.Generator().manual_seed(int(noise_seed.generate_state(1, np.uint64)[0] >> 1))
    optimizer = torch.optim.Adam(reward.ensemble.parameters(), lr=reward.config.lr)
    if reward.optimizer_state is not None:
        optimizer.load_state_dict(reward.optimizer_state)
    loss = meta_update(agent, reward.ensemble, optimizer, batch, torch.from_numpy(obs[seg]),
                       torch.from_numpy(act[seg]), label, generator)
    reward.optimizer_state = optimizer.state_dict()
    buffer.relabel(reward.predict)
    return loss
