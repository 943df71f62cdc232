"""Soft Actor-Critic, the project's own compact version, readable top to bottom.

The agent knows nothing about environments or where rewards come from: ``act`` maps observations to
actions, ``update`` takes one gradient step on a ``Batch`` drawn from a ``ReplayBuffer``. The env
loop (``prefdata.train_policy``) and online preference fine-tuning drive it and may relabel the
buffer's rewards with a learned reward model before sampling.

Settings follow B-Pref/PEBBLE's SAC: a tanh-squashed Gaussian actor whose log-std is squashed into
[log_std_min, log_std_max], two Q critics with Polyak-averaged targets updated every
``target_update_every`` steps, and a learned temperature aiming at entropy -act_dim.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from prefdata.common.errors import PrefDataError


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


# Table 1 of the paper (B-Pref/PEBBLE's SAC) and a CPU-sized default. The paper's 1024x2 networks run
# at about 2 updates/s on two cores; 256x256 at batch 256 runs at about 40/s on one thread.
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


class Batch(NamedTuple):
    """Transitions. obs, next_obs: (B, obs_dim); act: (B, act_dim); reward, not_done: (B, 1)."""

    obs: torch.Tensor
    act: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    not_done: torch.Tensor


@dataclass
class ReplayBuffer:
    """A ring buffer of transitions in numpy. ``reward`` is public so that a learned reward model
    can relabel it in place. obs, next_obs: (C, obs_dim) float32; act: (C, act_dim); reward,
    not_done: (C,) float32."""

    capacity: int
    obs_dim: int
    act_dim: int
    size: int = 0
    pos: int = 0
    obs: np.ndarray = field(init=False)
    act: np.ndarray = field(init=False)
    reward: np.ndarray = field(init=False)
    next_obs: np.ndarray = field(init=False)
    not_done: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.obs = np.zeros((self.capacity, self.obs_dim), np.float32)
        self.act = np.zeros((self.capacity, self.act_dim), np.float32)
        self.reward = np.zeros(self.capacity, np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), np.float32)
        self.not_done = np.zeros(self.capacity, np.float32)

    def add(self, obs: np.ndarray, act: np.ndarray, reward: float, next_obs: np.ndarray, done: bool) -> None:
        i = self.pos
        self.obs[i], self.act[i], self.reward[i], self.next_obs[i] = obs, act, reward, next_obs
        self.not_done[i] = 0.0 if done else 1.0
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        idx = rng.integers(0, self.size, size=batch_size)
        t = torch.from_numpy
        return Batch(t(self.obs[idx]), t(self.act[idx]), t(self.reward[idx, None]),
                     t(self.next_obs[idx]), t(self.not_done[idx, None]))

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled part, for a checkpoint."""
        n = self.size
        return {"obs": self.obs[:n], "act": self.act[:n], "reward": self.reward[:n],
                "next_obs": self.next_obs[:n], "not_done": self.not_done[:n],
                "pos": np.array(self.pos), "size": np.array(self.size)}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        n = int(arrays["size"])
        if n > self.capacity or arrays["obs"].shape[1:] != (self.obs_dim,) or arrays["act"].shape[1:] != (self.act_dim,):
            raise PrefDataError("checkpoint: the replay buffer does not match the env's dims or capacity")
        for name in ("obs", "act", "reward", "next_obs", "not_done"):
            getattr(self, name)[:n] = arrays[name]
        self.size, self.pos = n, int(arrays["pos"])


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """obs (B, obs_dim) -> mean and log-std (B, act_dim) of a Gaussian squashed by tanh."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig):
        super().__init__()
        self.net = mlp([obs_dim, *config.hidden, 2 * act_dim])
        self.log_std_min, self.log_std_max = config.log_std_min, config.log_std_max

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        # Squash rather than clip, so the bound never stops the gradient (as B-Pref does).
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(log_std) + 1)
        return mean, log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action (B, act_dim) in [-1, 1] and its log-probability (B, 1)."""
        mean, log_std = self(obs)
        std = log_std.exp()
        noise = torch.randn(mean.shape, generator=generator)
        u = mean + std * noise
        a = torch.tanh(u)
        log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
        # Change of variables through tanh, in the numerically stable form.
        log_prob -= (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1, keepdim=True)
        return a, log_prob


class Critic(nn.Module):
    """Two Q networks: (obs (B, obs_dim), act (B, act_dim)) -> q1, q2 (B, 1)."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig):
        super().__init__()
        self.q1 = mlp([obs_dim + act_dim, *config.hidden, 1])
        self.q2 = mlp([obs_dim + act_dim, *config.hidden, 1])

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, act], dim=-1)
        return self.q1(x), self.q2(x)


class SACAgent:
    """Actor, critics, targets, temperature and their optimisers. Deterministic given ``seed``."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig, seed: int = 0):
        self.obs_dim, self.act_dim, self.config = obs_dim, act_dim, config
        torch.manual_seed(seed)  # weight initialisation only; sampling uses self.generator
        self.generator = torch.Generator().manual_seed(seed + 1)
        self.actor = Actor(obs_dim, act_dim, config)
        self.critic = Critic(obs_dim, act_dim, config)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(config.init_temperature), requires_grad=True)
        self.target_entropy = -float(act_dim)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=config.alpha_lr)
        self.n_updates = 0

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
        a = a.numpy()
        return a[0] if single else a

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on critics (every call), actor and temperature (every
        ``actor_update_every``), then the targets (every ``target_update_every``)."""
        c = self.config
        with torch.no_grad():
            next_act, next_logp = self.actor.sample(batch.next_obs, self.generator)
            tq1, tq2 = self.critic_target(batch.next_obs, next_act)
            target_v = torch.min(tq1, tq2) - self.alpha * next_logp
            target_q = batch.reward + batch.not_done * c.gamma * target_v
        q1, q2 = self.critic(batch.obs, batch.act)
        critic_loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        metrics = {"critic_loss": critic_loss.item()}

        if self.n_updates % c.actor_update_every == 0:
            act, logp = self.actor.sample(batch.obs, self.generator)
            aq1, aq2 = self.critic(batch.obs, act)
            actor_loss = (self.alpha.detach() * logp - torch.min(aq1, aq2)).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            alpha_loss = (self.alpha * (-logp.detach() - self.target_entropy)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
            metrics.update(actor_loss=actor_loss.item(), alpha=self.alpha.item(), entropy=-logp.mean().item())

        if self.n_updates % c.target_update_every == 0:
            with torch.no_grad():
                for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
                    tp.lerp_(p, c.tau)
        self.n_updates += 1
        return metrics

    def reset_critic(self) -> None:
        """Fresh critics and targets (PEBBLE resets them after relabelling with a new reward)."""
        self.critic = Critic(self.obs_dim, self.act_dim, self.config)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=self.config.critic_lr)

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "alpha_opt": self.alpha_opt.state_dict(), "generator": self.generator.get_state(),
                "n_updates": self.n_updates}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.generator.set_state(state["generator"])
        self.n_updates = int(state["n_updates"])

    def actor_arrays(self) -> dict[str, np.ndarray]:
        """The actor's weights as numpy, named ``w0, b0, w1, b1, ...`` (w: (out, in))."""
        linears = [m for m in self.actor.net if isinstance(m, nn.Linear)]
        out: dict[str, np.ndarray] = {}
        for i, lin in enumerate(linears):
            out[f"w{i}"] = lin.weight.detach().numpy().copy()
            out[f"b{i}"] = lin.bias.detach().numpy().copy()
        return out
