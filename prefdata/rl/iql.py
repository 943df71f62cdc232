"""Implicit Q-Learning (Kostrikov et al., 2022) for offline RL on a dataset's transitions, with the
networks and hand-written gradients of the SAC agent (``prefdata.rl.nets``).

Per update, on a batch (s, a, r, s', not_done), in the order of the reference implementations:
1. value: ``V(s)`` regresses on the target critics' ``min_k Q'_k(s, a)`` with the expectile loss
   ``|tau - 1(u < 0)| u^2``, u = min Q' - V (tau = ``expectile``);
2. critics: each ``Q_k(s, a)`` regresses on ``r + gamma * not_done * V(s')``; the targets follow
   by Polyak averaging every update;
3. actor: advantage-weighted regression, ``mean(exp(beta * (min Q' - V)) * -log pi(a|s))`` with the
   weight clipped at ``max_weight`` and the advantage taken with V before its update; pi is a
   Gaussian with mean ``tanh(net(s))`` and a state-independent log-std, its learning rate on a cosine
   schedule over ``total_steps``.
With a zero reward everywhere and Q, V at zero, every weight is exp(0) = 1: the actor's update is
behaviour cloning (tests/test_iql.py). At temperature 0 every weight is exp(0) = 1 whatever the
(finite) critics say, so nothing reads them: the update is the actor's alone (behaviour cloning, %BC
on a filtered pool), the same actor bit for bit as the full update gives in eager mode (compiled,
the two are different graphs), and the critics and the value network stay at their initialisation.

Settings (``IQLConfig`` defaults) are those of Preference Transformer, Uni-RLHF and CORL's IQL on
MuJoCo locomotion: 2 x 256 networks, batch 256, lr 3e-4, expectile 0.7, temperature 3.0, gamma 0.99,
tau 0.005, weights clipped at 100.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from prefdata.common.errors import PrefDataError
from prefdata.rl import ops
from prefdata.rl.buffer import Batch
from prefdata.rl.nets import StackedMLP, fused_adam, linear_backward, linear_forward, linear_stack, linears

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""Bounds of the actor's log-std (as in CORL's IQL)."""


@dataclass
class IQLConfig:
    """Hyperparameters of IQL."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the actor, of each critic and of the value network."""
    batch_size: int = 256
    """Transitions per update."""
    lr: float = 3e-4
    """Adam learning rate of actor, critics and value network."""
    expectile: float = 0.7
    """tau of the value network's expectile regression (0.5: the mean; towards 1: the max)."""
    temperature: float = 3.0
    """beta of the advantage weights exp(beta * A)."""
    max_weight: float = 100.0
    """Clip of the advantage weights."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target critics (updated every step)."""
    total_steps: int = 1_000_000
    """Length of the actor's cosine learning-rate schedule (the run's number of updates)."""

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if not self.hidden or min(self.hidden) < 1:
            raise PrefDataError(f"iql: hidden sizes must be positive, got {self.hidden}")
        if not 0 < self.expectile < 1:
            raise PrefDataError(f"iql: the expectile must lie in (0, 1), got {self.expectile}")
        if self.batch_size < 1 or self.total_steps < 1:
            raise PrefDataError("iql: batch size and total steps must be >= 1")
        if self.temperature < 0 or self.max_weight <= 0:
            raise PrefDataError("iql: the temperature must be >= 0 and the weight clip > 0")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d


METRICS = ("q_loss", "v_loss", "actor_loss", "mean_weight", "mean_advantage")


class IQLAgent:
    """Actor, twin critics with targets, value network and their optimisers; deterministic given
    ``seed`` (weights from the agent's own generator; updates draw nothing). ``compile``: the
    gradient function as a ``torch.compile`` graph (docs/performance.md), off by default.
    ``train_critics``: at temperature 0, train the critics and the value network anyway (the actor
    does not read them; a fine-tuning start does)."""

    def __init__(self, obs_dim: int, act_dim: int, config: IQLConfig, seed: int = 0, compile: bool = False,
                 train_critics: bool = False):
        self.obs_dim, self.act_dim, self.config = obs_dim, act_dim, config
        g = torch.Generator().manual_seed(int(np.random.SeedSequence([seed, 0]).generate_state(1)[0]))
        self.actor = linear_stack([obs_dim, *config.hidden, act_dim], g)
        self.log_std = nn.Parameter(torch.zeros(act_dim))
        self.critic = StackedMLP([obs_dim + act_dim, *config.hidden, 1], g, n=2)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.value = StackedMLP([obs_dim, *config.hidden, 1], g, n=1)
        self.actor_opt = torch.optim.Adam([*self.actor.parameters(), self.log_std], lr=config.lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.lr, fused=True)
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=config.lr, fused=True)
        self.n_updates = 0
        self._metric_sums = torch.zeros(len(METRICS))
        self._metric_count = 0
        # compile: the gradient function as an inductor graph (as SACAgent's; not the eager bits)
        self._compiled = torch.compile(self._gradients, dynamic=False) if compile else None
        self.cloning = config.temperature == 0 and not train_critics
        """Every advantage weight is 1 and nothing else asks for the critics: only the actor is trained."""
        self._compiled_cloning = torch.compile(self._cloning_gradients, dynamic=False) if compile else None

    def actor_lr(self, step: int) -> float:
        """Cosine schedule from ``lr`` to 0 over ``total_steps`` updates."""
        c = self.config
        return 0.5 * c.lr * (1 + math.cos(math.pi * min(step, c.total_steps) / c.total_steps))

    @torch.no_grad()
    def update(self, batch: Batch) -> None:
        """One step of the value, the critics (then their targets) and the actor. Every gradient
        reads the parameters as they were before the step (the value regresses on the target critics,
        the critics on V(s') and the actor weighs by the advantage, all taken first), so one pure
        function computes them all and the three Adam steps follow it."""
        if self.cloning:
            a_grads, stats = (self._compiled_cloning or self._cloning_gradients)(batch.obs, batch.act)
        else:
            gradients = self._compiled or self._gradients
            v_grads, q_grads, a_grads, stats = gradients(batch.obs, batch.act, batch.reward, batch.not_done,
                                                         batch.next_obs)
            fused_adam(self.value_opt, [v_grads])
            fused_adam(self.critic_opt, [q_grads])
            ops.foreach_lerp_(list(self.critic_target.parameters()), list(self.critic.parameters()), self.config.tau)
        self.actor_opt.param_groups[0]["lr"] = self.actor_lr(self.n_updates)
        fused_adam(self.actor_opt, [a_grads])
        self.n_updates += 1
        self._metric_sums += stats
        self._metric_count += 1

    def _gradients(self, obs: torch.Tensor, act: torch.Tensor, reward: torch.Tensor, not_done: torch.Tensor,
                   next_obs: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor], list[torch.Tensor], torch.Tensor]:
        """The value's, the critics' and the actor's (with its log-std's) gradients, written out, and
        the step's metrics (``METRICS``, stacked)."""
        c = self.config
        B = obs.shape[0]
        sa = torch.cat([obs, act], dim=-1)
        target_q = self.critic_target.stacked(sa).amin(0)  # (B, 1)
        next_v = self.value.stacked(next_obs)[0]
        # 1. Value: expectile regression on the target critics.
        v, v_acts = self.value.forward_cached(obs)
        adv = target_q - v[0]  # (B, 1)
        weight = torch.where(adv < 0, 1.0 - c.expectile, c.expectile)
        v_loss = (weight * adv.square()).mean()
        v_grads, _ = self.value.backward(v_acts, (weight * adv).mul_(-2.0 / B).unsqueeze(0))
        # 2. Critics: TD on V(s'); the mean of the two critics' squared errors.
        y = torch.addcmul(reward, not_done, next_v, value=c.gamma)
        q, q_acts = self.critic.forward_cached(sa)
        diff = q - y
        q_loss = diff.square().mean()
        q_grads, _ = self.critic.backward(q_acts, diff.mul_(2.0 / diff.numel()))
        # 3. Actor: advantage-weighted log-likelihood of the dataset's actions.
        w = (adv * c.temperature).exp_().clamp_(max=c.max_weight)  # (B, 1)
        a_grads, actor_loss = self._actor_gradients(obs, act, w)
        stats = torch.stack([q_loss, v_loss, actor_loss, w.mean(), adv.mean()])
        return v_grads, q_grads, a_grads, stats

    def _cloning_gradients(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """The actor's gradients with every weight 1 (temperature 0), and the metrics (the critics'
        and the advantage's NaN: not computed)."""
        w = torch.ones((obs.shape[0], 1))
        a_grads, actor_loss = self._actor_gradients(obs, act, w)
        nan = torch.tensor(math.nan)
        return a_grads, torch.stack([nan, nan, actor_loss, w.mean(), nan])

    def _actor_gradients(self, obs: torch.Tensor, act: torch.Tensor,
                         w: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """The actor's (with its log-std's) gradients of ``mean(w * -log pi(act | obs))``, written out."""
        B = obs.shape[0]
        layers = linears(self.actor)
        out, a_acts = linear_forward(layers, obs)
        mean = torch.tanh(out)
        log_std = self.log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        inv_var = torch.exp(-2 * log_std)
        z = act - mean
        log_prob = (-0.5 * z.square() * inv_var - log_std).sum(-1, keepdim=True) - 0.5 * math.log(2 * math.pi) * self.act_dim
        actor_loss = -(w * log_prob).mean()
        wz = (w / B) * z * inv_var  # -d loss / d mean
        d_out = wz.mul_(mean.square().neg_().add_(1.0)).neg_()
        grads = linear_backward(layers, a_acts, d_out)
        inside = (self.log_std >= LOG_STD_MIN) & (self.log_std <= LOG_STD_MAX)
        d_log_std = -((w / B) * (z.square() * inv_var - 1)).sum(0) * inside
        return [*grads, d_log_std], actor_loss

    def metrics(self) -> dict[str, float]:
        """Means over the updates since the last call."""
        n = self._metric_count
        out = {k: v / n for k, v in zip(METRICS, self._metric_sums.tolist())} if n else {}
        self._metric_sums.zero_()
        self._metric_count = 0
        return out

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action tanh(net(obs)), obs (obs_dim,) or (B, obs_dim)."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        return torch.tanh(self.actor(x)).numpy()

    def actor_arrays(self) -> dict[str, np.ndarray]:
        """The actor as a ``prefdata.policy`` snapshot (w0, b0, ...): the last layer padded with zero
        rows for the log-std head, so ``NumpyPolicy.act`` gives tanh(net(obs))."""
        out: dict[str, np.ndarray] = {}
        layers = linears(self.actor)
        for i, lin in enumerate(layers):
            w, b = lin.weight.detach().numpy().copy(), lin.bias.detach().numpy().copy()
            if i == len(layers) - 1:
                w = np.concatenate([w, np.zeros_like(w)])
                b = np.concatenate([b, np.zeros_like(b)])
            out[f"w{i}"], out[f"b{i}"] = w, b
        return out

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "log_std": self.log_std.detach().clone(),
                "critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
                "value": self.value.state_dict(), "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "value_opt": self.value_opt.state_dict(),
                "n_updates": self.n_updates}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        with torch.no_grad():
            self.log_std.copy_(state["log_std"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.value.load_state_dict(state["value"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.value_opt.load_state_dict(state["value_opt"])
        self.n_updates = int(state["n_updates"])


# ------------------------------------------------------------------ the trained agent, for fine-tuning

OFFLINE_AGENT_FORMAT = "prefdata-iql-agent-v1"
"""What ``offline_agent_state`` writes (``agent.safetensors`` of a ``reward-eval policy`` run)."""


def fold_actor_input(arrays: dict[str, np.ndarray], mean: np.ndarray, std: np.ndarray) -> dict[str, np.ndarray]:
    """An actor snapshot's arrays (first layer ``w0`` (out, in), ``b0``) that take raw observations
    from those of an actor trained on ``(obs - mean) / std``: ``W (x - m) / s + b`` rewritten as
    ``(W / s) x + (b - (W / s) m)``."""
    w = arrays["w0"].astype(np.float64) / std[None, :]
    return {**arrays, "w0": w.astype(np.float32), "b0": (arrays["b0"] - w @ mean).astype(np.float32)}


def fold_stacked_input(state: dict[str, torch.Tensor], mean: np.ndarray, std: np.ndarray) -> dict[str, torch.Tensor]:
    """The same for a ``StackedMLP``'s state (``weight0`` (n, in, out), ``bias0`` (n, 1, out)) whose
    first ``len(mean)`` inputs are standardised observations (a critic's are followed by the action's,
    left as they are)."""
    d = len(mean)
    w = state["weight0"].double().clone()
    w[:, :d, :] /= torch.from_numpy(std)[None, :, None]
    shift = torch.einsum("i,nio->no", torch.from_numpy(mean), w[:, :d, :]).unsqueeze(1)
    return {**state, "weight0": w.float(), "bias0": (state["bias0"].double() - shift).float()}


def offline_agent_state(agent: IQLAgent, obs_stats: tuple[np.ndarray, np.ndarray] | None, meta: dict) -> dict:
    """What a trained IQL agent brings to online fine-tuning, every network on raw observations
    (``obs_stats``: the (mean, std) it was trained to standardise with, folded into the first layers):
    the actor's arrays as a policy snapshot holds them, its state-independent log-std, the twin critics
    and their targets and the value network. ``meta``: where it came from (env, reward, run, dataset)."""
    def stacked(module: StackedMLP) -> dict[str, torch.Tensor]:
        s = {k: v.detach().clone() for k, v in module.state_dict().items()}
        return s if obs_stats is None else fold_stacked_input(s, *obs_stats)

    actor = agent.actor_arrays()
    if obs_stats is not None:
        actor = fold_actor_input(actor, *obs_stats)
    return {"format": OFFLINE_AGENT_FORMAT, "obs_dim": agent.obs_dim, "act_dim": agent.act_dim,
            "hidden": list(agent.config.hidden), "n_updates": agent.n_updates, "meta": meta,
            "actor": {k: torch.from_numpy(v) for k, v in actor.items()},
            "log_std": agent.log_std.detach().clamp(LOG_STD_MIN, LOG_STD_MAX).clone(),
            "critic": stacked(agent.critic), "critic_target": stacked(agent.critic_target),
            "value": stacked(agent.value)}


def load_offline_agent(path) -> dict:
    """The state ``offline_agent_state`` saved (``prefdata.common.checkpoint.save_state``), checked:
    a foreign, damaged or inconsistent file is a PrefDataError naming it."""
    from pathlib import Path

    from prefdata.common.checkpoint import check_tree, load_state

    path = Path(path)
    if not path.is_file():
        raise PrefDataError(f"{path}: no such file (a `reward-eval policy` run writes it when it finishes)")
    state = load_state(path)
    if not isinstance(state, dict) or state.get("format") != OFFLINE_AGENT_FORMAT:
        raise PrefDataError(f"{path}: not an IQL agent of this project (format {OFFLINE_AGENT_FORMAT})")
    check_tree(state, {"format": str, "obs_dim": int, "act_dim": int, "hidden": list, "n_updates": int, "meta": dict,
                       "actor": dict, "log_std": torch.Tensor, "critic": dict, "critic_target": dict, "value": dict},
               path)
    obs_dim, act_dim, hidden = state["obs_dim"], state["act_dim"], [int(h) for h in state["hidden"]]
    sizes = [obs_dim, *hidden, act_dim]
    for i in range(len(sizes) - 1):
        rows = sizes[i + 1] * (2 if i == len(sizes) - 2 else 1)  # the snapshot's last layer has the log-std rows
        w, b = state["actor"].get(f"w{i}"), state["actor"].get(f"b{i}")
        if w is None or b is None or tuple(w.shape) != (rows, sizes[i]) or tuple(b.shape) != (rows,):
            raise PrefDataError(f"{path}: the actor's layer {i} does not map {sizes[i]} to {rows}")
    for name, width_in in (("critic", obs_dim + act_dim), ("critic_target", obs_dim + act_dim), ("value", obs_dim)):
        w0 = state[name].get("weight0")
        if w0 is None or w0.ndim != 3 or w0.shape[1] != width_in:
            raise PrefDataError(f"{path}: its {name} does not take {width_in} inputs")
    if tuple(state["log_std"].shape) != (act_dim,):
        raise PrefDataError(f"{path}: its log-std has shape {tuple(state['log_std'].shape)}, not ({act_dim},)")
    return state
