"""Soft Actor-Critic at the core's limit: the same algorithm as B-Pref/PEBBLE's SAC, written so that
one update is a handful of large kernels rather than many small ones.

Algorithm (unchanged from the project's first agent): a tanh-squashed Gaussian actor whose log-std
is squashed into [log_std_min, log_std_max]; two Q critics trained on the soft TD target
``r + gamma * not_done * (min(Q1', Q2')(s', a') - alpha * log pi(a'|s'))`` with Polyak-averaged
targets updated every ``target_update_every`` steps; the actor (every ``actor_update_every`` steps)
on ``alpha * log pi(a|s) - min(Q1, Q2)(s, a)`` with the critics just updated; a learned temperature
aiming at entropy ``-act_dim``.

What makes it fast (each measured by ``benchmarks/sac_speed.py``):
- the two critics are ONE module with stacked weights ``(2, in, out)``: one batched matmul per
  layer for both, one Adam over both;
- the gradients are written out by hand (``_critic_gradients``, ``_actor_gradients``): the same quantities
  autograd would compute, as a few batched matmuls and fused element-wise passes, with no graph to
  build and no weight gradient nobody reads (the actor's loss needs only the critics' gradient with
  respect to the action). ``tests/test_sac.py`` checks them against the losses written plainly and
  differentiated by autograd;
- Adam is PyTorch's fused CPU kernel called on the optimisers' own state (the ``torch.optim.Adam``
  objects keep it, so checkpoints and MRN read it as usual), actor and temperature in one call;
- no host synchronisation in ``update``: metrics are summed on-tensor and read by ``metrics()``;
- in-place activations, one ``foreach_lerp_`` for the target critics (the private kernels all
  through ``prefdata.rl.ops``);
- no global RNG: weights are drawn from the agent's own generator, noise from another.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from prefdata.common.errors import PrefDataError
from prefdata.rl import ops
from prefdata.rl.buffer import Batch
from prefdata.rl.nets import StackedMLP, fused_adam, linear_backward, linear_forward, linear_stack, linears


@dataclass
class SACConfig:
    """Hyperparameters of the agent (network sizes, optimisers, targets)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of each critic."""
    batch_size: int = 256
    """Transitions per gradient step."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    alpha_lr: float = 1e-4
    """Adam learning rate of log(temperature)."""
    init_temperature: float = 0.1
    """Initial entropy temperature alpha."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target critics."""
    target_update_every: int = 2
    """Update the target critics every this many gradient steps."""
    actor_update_every: int = 1
    """Update the actor and temperature every this many gradient steps."""
    log_std_min: float = -5.0
    """Lower bound of the actor's log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log standard deviation."""

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if not self.hidden or min(self.hidden) < 1:
            raise PrefDataError(f"sac: hidden sizes must be positive, got {self.hidden}")
        if self.batch_size < 1:
            raise PrefDataError(f"sac: batch size must be >= 1, got {self.batch_size}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d


# Table 1 of the paper (B-Pref/PEBBLE's SAC) and two CPU-sized presets.
SAC_PRESETS: dict[str, SACConfig] = {
    "cpu": SACConfig(),
    "small": SACConfig(hidden=(128, 128), batch_size=256),
    "paper-dmc": SACConfig(hidden=(1024, 1024), batch_size=1024, actor_lr=5e-4, critic_lr=5e-4),
    "paper-quadruped": SACConfig(hidden=(1024, 1024), batch_size=1024, actor_lr=1e-4, critic_lr=1e-4),
    "paper-metaworld": SACConfig(hidden=(256, 256, 256), batch_size=512, actor_lr=3e-4, critic_lr=3e-4),
}


def sac_preset(name: str) -> SACConfig:
    if name not in SAC_PRESETS:
        raise PrefDataError(f"unknown SAC preset {name!r}; known: {', '.join(SAC_PRESETS)}")
    return copy.deepcopy(SAC_PRESETS[name])


def squashed_log_prob(u: torch.Tensor, noise: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log pi(tanh(u) | s) (B, 1) of the pre-squash sample u = mean + exp(log_std) * noise, each
    (B, act_dim): log N(u; mean, std) minus the tanh change of variables, log(1 - tanh(u)^2), in
    the stable form 2 (log 2 - u - softplus(-2u)); summed over action dims in one reduction."""
    return ((-0.5 * noise.square() - log_std - 2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1, keepdim=True)
            - 0.5 * math.log(2 * math.pi) * u.shape[-1])


class Actor(nn.Module):
    """obs (B, obs_dim) -> mean and log-std (B, act_dim) of a Gaussian squashed by tanh.
    ``net`` is a plain Sequential of Linear and ReLU layers (``prefdata.policy`` runs its weights)."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig, generator: torch.Generator):
        super().__init__()
        self.net = linear_stack([obs_dim, *config.hidden, 2 * act_dim], generator)
        self.log_std_min, self.log_std_max = config.log_std_min, config.log_std_max

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        # Squash rather than clip, so the bound never stops the gradient (as B-Pref does).
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(log_std) + 1)
        return mean, log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action (B, act_dim) in [-1, 1] and its log-probability (B, 1)."""
        mean, log_std = self(obs)
        noise = torch.randn(mean.shape, generator=generator)
        u = mean + log_std.exp() * noise
        return torch.tanh(u), squashed_log_prob(u, noise, log_std)


class TwinCritic(StackedMLP):
    """Two Q networks (``n`` in general) as one stacked module (``prefdata.rl.nets.StackedMLP``).
    (obs (B, obs_dim), act (B, act_dim)) -> q1, q2 (B, 1)."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig, generator: torch.Generator, n: int = 2):
        super().__init__([obs_dim + act_dim, *config.hidden, 1], generator, n)

    def q_values(self, obs: torch.Tensor, act: torch.Tensor, detach_weights: bool = False) -> torch.Tensor:
        """(n, B, 1) Q-values of every network. ``detach_weights``: gradients flow to the inputs only."""
        return self.stacked(torch.cat([obs, act], dim=-1), detach_weights)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = self.q_values(obs, act)
        return q[0], q[1]


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused CPU kernel (one call for all parameters), as fast as foreach here and
    numerically Adam's usual update."""
    return torch.optim.Adam(params, lr=lr, fused=True)


METRICS = ("critic_loss", "actor_loss", "alpha", "entropy")


class SACAgent:
    """Actor, critics, targets, temperature and their optimisers. Deterministic given ``seed``:
    weights come from ``SeedSequence([seed, 0])``'s generator, action noise from ``seed + 1``'s
    (``self.generator``); the global torch generator is never touched.

    ``compile``: the two gradient functions as ``torch.compile`` (inductor) graphs, 1.1-1.25x the
    updates a second at walker's sizes after 15-30 s of compilation (docs/performance.md); not the
    eager path's bits (within 1e-4 of the autograd reference, deterministic), so it is off by default."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig, seed: int = 0, compile: bool = False):
        self.obs_dim, self.act_dim, self.config = obs_dim, act_dim, config
        self.init_generator = torch.Generator().manual_seed(int(np.random.SeedSequence([seed, 0]).generate_state(1)[0]))
        self.generator = torch.Generator().manual_seed(seed + 1)
        self.actor = Actor(obs_dim, act_dim, config, self.init_generator)
        self.critic = TwinCritic(obs_dim, act_dim, config, self.init_generator)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(config.init_temperature), requires_grad=True)
        self.target_entropy = -float(act_dim)
        # Actor and temperature step together: one fused Adam with a group each (their own lr).
        self.actor_opt = torch.optim.Adam([{"params": list(self.actor.parameters()), "lr": config.actor_lr},
                                           {"params": [self.log_alpha], "lr": config.alpha_lr}], fused=True)
        self.critic_opt = _adam(self.critic.parameters(), config.critic_lr)
        self.n_updates = 0
        self._metric_sums = torch.zeros(len(METRICS))
        self._metric_counts = [0, 0]  # critic updates, actor updates since the last metrics()
        self._compiled = None
        if compile:  # the two gradient functions as inductor graphs; Adam and the targets stay eager
            self._compiled = (torch.compile(self._critic_gradients, dynamic=False),
                              torch.compile(self._actor_gradients, dynamic=False))

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """obs (obs_dim,) or (B, obs_dim) -> action of the same leading shape, float32 in [-1, 1]."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        single = x.ndim == 1
        x = x[None] if single else x
        a = torch.tanh(self.actor(x)[0]) if deterministic else self.actor.sample(x, self.generator)[0]
        out = a.numpy()
        return out[0] if single else out

    def update(self, batch: Batch) -> None:
        """One gradient step on the critics (every call), the actor and temperature (every
        ``actor_update_every``), then the targets (every ``target_update_every``). Reads nothing
        back to Python: ``metrics()`` does, when asked. The noise is drawn here, in the order the
        steps use it, so that the two gradient functions are pure (what ``compile`` needs)."""
        c = self.config
        critic_gradients, actor_gradients = self._compiled or (self._critic_gradients, self._actor_gradients)
        with torch.no_grad():
            alpha = self.log_alpha.exp()
            B = batch.obs.shape[0]
            next_noise = torch.randn((B, self.act_dim), generator=self.generator)
            grads, critic_loss = critic_gradients(batch.obs, batch.act, batch.reward, batch.not_done,
                                                  batch.next_obs, next_noise)
            fused_adam(self.critic_opt, [grads])
            sums = self._metric_sums
            sums[0] += critic_loss
            self._metric_counts[0] += 1
            if self.n_updates % c.actor_update_every == 0:
                noise = torch.randn((B, self.act_dim), generator=self.generator)
                grads, alpha_grad, actor_loss, logp_mean = actor_gradients(batch.obs, noise)
                fused_adam(self.actor_opt, [grads, [alpha_grad]])
                sums[1] += actor_loss
                sums[2] += alpha
                sums[3] -= logp_mean
                self._metric_counts[1] += 1
            if self.n_updates % c.target_update_every == 0:
                ops.foreach_lerp_(list(self.critic_target.parameters()), list(self.critic.parameters()), c.tau)
        self.n_updates += 1

    def _critic_gradients(self, obs: torch.Tensor, act: torch.Tensor, reward: torch.Tensor, not_done: torch.Tensor,
                          next_obs: torch.Tensor, next_noise: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """The gradient of ``sum_k mean((Q_k(s, a) - target_q)^2)`` (written out, ``StackedMLP.backward``)
        and the loss (0-d), target_q the soft TD target with a' drawn with ``next_noise`` (B, act_dim)."""
        alpha = self.log_alpha.exp()
        mean, log_std = self.actor(next_obs)
        u = mean + log_std.exp() * next_noise
        next_act, next_logp = torch.tanh(u), squashed_log_prob(u, next_noise, log_std)
        target_v = self.critic_target.q_values(next_obs, next_act).amin(0) - alpha * next_logp
        target_q = torch.addcmul(reward, not_done, target_v, value=self.config.gamma)
        q, acts = self.critic.forward_cached(torch.cat([obs, act], dim=-1))
        diff = q - target_q  # (n, B, 1)
        loss = diff.square().mean(dim=(1, 2)).sum()
        grads, _ = self.critic.backward(acts, diff.mul_(2.0 / diff.shape[1]))
        return grads, loss

    def _actor_gradients(self, obs: torch.Tensor, noise: torch.Tensor
                         ) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
        """The gradients of the actor's ``mean(alpha * log pi(a|s) - min_k Q_k(s, a))``, a = the
        reparameterised sample with ``noise`` (B, act_dim), through the critics just updated, and of the
        temperature's ``mean(alpha * (-log pi - target_entropy))``, written out. Returns the actor's
        gradients, the temperature's, the actor loss and the mean log-probability (0-d each)."""
        actor, critic = self.actor, self.critic
        alpha = self.log_alpha.exp()
        layers = linears(actor.net)
        B, A = obs.shape[0], self.act_dim
        h, acts = linear_forward(layers, obs)
        mean, raw = h[:, :A], h[:, A:]
        t = torch.tanh(raw)
        half_range = 0.5 * (actor.log_std_max - actor.log_std_min)
        log_std = t.add(1.0).mul_(half_range).add_(actor.log_std_min)
        std = log_std.exp()
        std_noise = std.mul_(noise)  # std is not needed again on its own
        u = mean + std_noise
        a = torch.tanh(u)
        log_prob = squashed_log_prob(u, noise, log_std)
        # Critic forward on (s, a), keeping the activations; only the action's gradient is needed.
        q, c_acts = critic.forward_cached(torch.cat([obs, a], dim=-1))
        q_min, which = q.min(0)  # (B, 1) each
        actor_loss = (alpha * log_prob - q_min).mean()
        # d loss / d q_k: -1/B where network k holds the minimum.
        g = torch.zeros_like(q).scatter_(0, which.unsqueeze(0), -1.0 / B)
        _, d_x = critic.backward(c_acts, g, weight_grads=False, input_grad=True)
        assert d_x is not None
        d_act = d_x[:, :, obs.shape[1]:].sum(0)  # (B, A)
        # Through a = tanh(u) and log pi: d log pi / d u = 2 tanh(u) (the tanh correction),
        # d log pi / d log_std = -1 per dimension; u = mean + std * noise.
        coef = alpha / B
        du = d_act.mul_(1 - a.square()).addcmul_(a, coef.expand(1, 1), value=2.0)
        d_log_std = (du * std_noise).sub_(coef)
        d_raw = d_log_std.mul_(1 - t.square()).mul_(half_range)
        grads = linear_backward(layers, acts, torch.cat([du, d_raw], dim=-1))
        logp_mean = log_prob.mean()
        alpha_grad = (alpha * (-logp_mean - self.target_entropy)).reshape(())
        return grads, alpha_grad, actor_loss, logp_mean

    def metrics(self) -> dict[str, float]:
        """Means of the losses, temperature and entropy over the updates since the last call."""
        sums = self._metric_sums.tolist()
        n_critic, n_actor = self._metric_counts
        out: dict[str, float] = {}
        if n_critic:
            out["critic_loss"] = sums[0] / n_critic
        if n_actor:
            out.update(actor_loss=sums[1] / n_actor, alpha=sums[2] / n_actor, entropy=sums[3] / n_actor)
        self._metric_sums.zero_()
        self._metric_counts = [0, 0]
        return out

    def reset_critic(self, seed: int | None = None) -> None:
        """Fresh critics and targets (PEBBLE resets them after relabelling with a new reward), drawn
        from the agent's own weight generator (reseeded with ``seed`` if given), so a run repeats
        without touching global state."""
        if seed is not None:
            self.init_generator.manual_seed(int(seed))
        self.critic = TwinCritic(self.obs_dim, self.act_dim, self.config, self.init_generator)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_opt = _adam(self.critic.parameters(), self.config.critic_lr)

    @torch.no_grad()
    def start_from_offline(self, offline: dict) -> None:
        """Take the networks of a trained IQL agent (``prefdata.rl.iql.offline_agent_state``, every
        network on raw observations): the actor's hidden layers and mean head as they are, so the
        deterministic action ``tanh(mean)`` is IQL's; its log-std head's weights zero and its bias the
        raw value this actor squashes into IQL's state-independent log-std (clipped to within 0.1% of
        the bounds' range, where the squash is not flat);
        the twin critics and their targets as IQL trained them (the same layout). The optimisers start
        fresh. The networks' sizes must be IQL's (``hidden``)."""
        if (offline["obs_dim"], offline["act_dim"]) != (self.obs_dim, self.act_dim):
            raise PrefDataError(f"the IQL agent takes obs {offline['obs_dim']} / act {offline['act_dim']}, this "
                                f"task {self.obs_dim} / {self.act_dim}")
        if tuple(offline["hidden"]) != tuple(self.config.hidden):
            raise PrefDataError(f"the IQL agent's networks are {offline['hidden']} wide, the SAC agent's "
                                f"{list(self.config.hidden)}")
        layers = linears(self.actor.net)
        a = self.act_dim
        for i, lin in enumerate(layers):
            w, b = offline["actor"][f"w{i}"], offline["actor"][f"b{i}"]
            if i < len(layers) - 1:
                lin.weight.copy_(w)
                lin.bias.copy_(b)
                continue
            lin.weight[:a].copy_(w[:a])
            lin.weight[a:].zero_()
            lin.bias[:a].copy_(b[:a])
            lo, hi = self.config.log_std_min, self.config.log_std_max
            # In [1e-3, 1 - 1e-3] of the range: at its very ends tanh is flat and the head could not move.
            unit = ((offline["log_std"].double().clamp(lo, hi) - lo) / (hi - lo)).clamp(1e-3, 1 - 1e-3)
            lin.bias[a:].copy_(torch.atanh(2 * unit - 1).float())
        self.critic.load_state_dict(offline["critic"])
        self.critic_target.load_state_dict(offline["critic_target"])
        self.actor_opt = torch.optim.Adam([{"params": list(self.actor.parameters()), "lr": self.config.actor_lr},
                                           {"params": [self.log_alpha], "lr": self.config.alpha_lr}], fused=True)
        self.critic_opt = _adam(self.critic.parameters(), self.config.critic_lr)

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "generator": self.generator.get_state(), "init_generator": self.init_generator.get_state(),
                "n_updates": self.n_updates}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.generator.set_state(state["generator"])
        self.init_generator.set_state(state["init_generator"])
        self.n_updates = int(state["n_updates"])

    def actor_arrays(self) -> dict[str, np.ndarray]:
        """The actor's weights as numpy, named ``w0, b0, w1, b1, ...`` (w: (out, in))."""
        out: dict[str, np.ndarray] = {}
        for i, lin in enumerate(linears(self.actor.net)):
            out[f"w{i}"] = lin.weight.detach().numpy().copy()
            out[f"b{i}"] = lin.bias.detach().numpy().copy()
        return out
