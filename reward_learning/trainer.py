"""Training a reward ensemble on a preference dataset: PEBBLE's update, a method's changes to it
(``--method``, reward_learning.methods), optionally with MCP mixup on top.

One gradient step (paper Eq. 2 and 8): each member m takes its own batch of pairs, gathers both
segments' steps, sums its per-step rewards into Bradley-Terry logits and takes the soft
cross-entropy against the label distributions; with mixup, the member's batch is mixed with a
shuffle of itself (mixup.py) and the loss is the mean over the original and mixed pairs (the
official code's concatenation), or over the mixed pairs alone. The members' losses are summed and
one Adam step updates every member. A method changes the targets, weights, per-pair loss or adds
inputs and loss terms (``member_loss`` runs its hooks).

Random streams (spawned from the seed in this fixed order): validation split, initial weights,
batch order, mixup draws, SURF draws (crops, unlabelled pairs). PEBBLE, MCP and every method's runs
of one seed thus share split, init and batch order. The other methods draw nothing: their choices
(co-teaching's small-loss pairs, RIME's bounds) follow from the batch and the model.
Everything random in an epoch is drawn at its start, so a checkpoint at an epoch boundary (weights,
Adam state, generator states) resumes to exactly the uninterrupted run.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prefdata.common.errors import PrefDataError, naming
from prefdata.format import file_hash
from prefdata.format import load as load_dataset
from reward_learning import run as runs
from reward_learning.batches import BatchOrder, LabelledPairs, SegmentGather, read_pairs, split_validation
from reward_learning.config import ENSEMBLE_MODES, SCHEDULES, Plan, State, TrainConfig, make_plan
from reward_learning.losses import correct_and_counted, preference_prob, segment_logits, soft_cross_entropy
from reward_learning.methods.base import MemberReward, Method, TrainingView
from reward_learning.mixup import MixupSpec, draw_mixing, mix_pairs
from reward_learning.model import RewardEnsemble

__all__ = ["ENSEMBLE_MODES", "SCHEDULES", "Diverged", "Plan", "State", "TrainConfig", "Trainer", "make_plan",
           "member_loss", "train"]

VAL_CHUNK = 512
"""Validation pairs per forward pass: bounds memory on large validation sets."""
MEMO_MAX_PAIRS = 4096
"""Training pairs the per-epoch memorisation metrics look at: bounds their cost on large datasets."""
VAL_KEYS = ("val_loss", "val_acc", "val_oracle_acc", "val_conf")
MEMO_KEYS = ("memorized_frac", "train_acc_clean")
MEMO_CLEAN_PAIRS = 512
"""Uncorrupted pairs among those that ``train_acc_clean`` is measured on (evenly spaced): the
corrupted ones are all looked at, the clean ones only estimate an accuracy (standard error at most
2.2 points), and they were most of the per-epoch metrics' cost."""


@contextlib.contextmanager
def torch_settings(threads: int, device: torch.device) -> Iterator[None]:
    """Thread count and deterministic algorithms for the run, restored afterwards.

    Deterministic mode also fills every new tensor's memory with NaN by default, a debugging aid
    that cost 6% of a 3 x 256 step (``aten::fill_`` inside every ``empty``); no kernel the run uses
    reads memory it did not write, so it is turned off for the run (weights unchanged bit for bit:
    ``benchmarks/bit_identity.py``)."""
    fill: Any = torch.utils.deterministic  # a module whose setting is a property
    old_threads, old_det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    old_fill = fill.fill_uninitialized_memory
    if device.type == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    fill.fill_uninitialized_memory = False
    try:
        yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)
        fill.fill_uninitialized_memory = old_fill


def resolve_device(name: str) -> torch.device:
    try:
        device = torch.device(name)
    except RuntimeError:
        raise PrefDataError(f"--device {name!r} is not a device: give 'cpu', 'cuda' or 'cuda:N'") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise PrefDataError("device 'cuda' requested but no CUDA GPU is available to PyTorch here")
    return device


def member_loss(method: Method, mixup_mode: str, forward: MemberReward, peer: MemberReward, idx: torch.Tensor,
                x: torch.Tensor, y: torch.Tensor, lam: torch.Tensor | None, perm: torch.Tensor | None,
                draws: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """One member's (or, batched, every member's) loss on its batch, the method's hooks in order.

    idx: (..., b) training-pair indices; x: (..., b, 2, H, D); y: (..., b, 2); lam, perm: mixup's
    (mixup.mix_pairs) or None; draws: the method's per-step draws for these members. Returns
    (loss (...), logits (..., b, 2) of the original pairs on their full stored segments, detached).
    """
    b = y.shape[-2]
    y = method.targets(idx, y)
    w = method.weights(idx, x, y, peer)
    if lam is not None:
        assert perm is not None, "mixup draws a shuffle with every lambda"
        x_mix, y_mix = mix_pairs(x, y, lam, perm)
        w_mix = None if w is None else w * torch.gather(w, -1, perm)  # a mixed pair counts if both of its pairs do
        if mixup_mode == "both":
            x_in, y_in = torch.cat([x, x_mix], dim=-4), torch.cat([y, y_mix], dim=-2)
            w_in = None if w is None or w_mix is None else torch.cat([w, w_mix], dim=-1)
        else:
            x_in, y_in, w_in = x_mix, y_mix, w_mix
    else:
        x_in, y_in, w_in = x, y, w
    extra = method.extra_inputs(draws)
    n_in = x_in.shape[-4]
    net_in = x_in if extra is None else torch.cat([x_in, extra], dim=-4)  # one pass for both
    lead = net_in.shape[:-4]
    r = forward(net_in.reshape(lead + (-1, net_in.shape[-1]))).reshape(net_in.shape[:-1])  # (..., n, 2, H)
    r_l = r if extra is None else r[..., :n_in, :, :]
    per_pair = method.pair_loss(method.logits(r_l, draws), y_in)
    if w_in is None:
        loss = per_pair.mean(-1)
    else:
        loss = (w_in * per_pair).sum(-1) / w_in.sum(-1).clamp_min(1.0)
    if extra is not None:
        loss = loss + method.extra_loss(r[..., n_in:, :, :], draws)
    if lam is not None and mixup_mode == "mixed-only":
        with torch.no_grad():
            own = segment_logits(forward(x.reshape(lead + (-1, x.shape[-1]))).reshape(x.shape[:-1]))
    else:
        own = segment_logits(r_l[..., :b, :, :].detach())
    return loss, own


class Diverged(PrefDataError):
    """Training produced a non-finite loss or weight."""


class Trainer:
    """One run's training over prepared pairs: ``fit`` runs the epochs (reward-train and every online
    reward update alike), ``epoch`` one of them, ``step`` one gradient step.

    ``rngs``: the run's random streams ('order', 'mixup', 'surf'), drawn from as the epochs go; the
    caller keeps them (a checkpoint saves their states)."""

    def __init__(self, config: TrainConfig, mixup: MixupSpec, gather: SegmentGather, train: LabelledPairs,
                 val: LabelledPairs, model: RewardEnsemble, device: torch.device, method: Method,
                 rngs: dict[str, np.random.Generator]):
        self.config, self.mixup, self.gather, self.model, self.device = config, mixup, gather, model, device
        self.batched = config.ensemble == "batched" or (config.ensemble == "auto" and device.type == "cuda")
        self.segment_length = int(gather.offsets.numel())
        self.train = train
        self.train_start = torch.from_numpy(train.start).to(device)
        self.train_label = torch.from_numpy(train.label).to(device)
        self.train_corrupted = None if train.corrupted is None else torch.from_numpy(train.corrupted).to(device)
        """(N,) bool, or None where the dataset does not know which labels were corrupted."""
        self.val = val
        self.optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
        self.order = BatchOrder(len(train), config.members, config.batch, config.schedule == "mcp")
        self.plan = make_plan(config, len(train))
        self.rngs = rngs
        self.method_state: dict = {}
        self.method = method
        method.bind(TrainingView(
            label=self.train_label, corrupted=self.train_corrupted,
            train_logits=lambda: self.member_logits(self.train.start),
            val_label=torch.from_numpy(val.label).to(device), val_logits=lambda: self.member_logits(self.val.start),
            rng=rngs["surf"], device=device, gather=gather, segment_length=self.segment_length))
        if mixup.adapt != "none" and len(val) == 0:
            raise PrefDataError("mixup: adapt=calibration follows the validation split, and there is none; "
                                "give --val-fraction > 0")

    # -- the whole schedule
    def fit(self, state: State, after_epoch: Callable[[dict, State], None] | None = None,
            progress: bool = False, min_steps: int = 0) -> float:
        """Epochs from ``state`` until the schedule ends: 'pebble' stops once an epoch's training
        accuracy exceeds ``early_stop_acc``, every schedule at its step budget. ``state`` is updated
        after each epoch (its ``method_state`` is the method's, carried over from earlier fits), then
        ``after_epoch(metrics, state)`` runs (reward-train writes metrics and a checkpoint there).
        ``min_steps``: no early stop before this many steps of this fit (online sessions). Returns
        the seconds spent."""
        from tqdm import tqdm

        plan, cfg = self.plan, self.config
        self.method_state = state.method_state
        bar = tqdm(total=plan.total_steps, initial=state.step, desc="reward-train", unit="step",
                   disable=not progress, leave=False)
        started = time.perf_counter()
        try:
            while not state.stopped and state.step < plan.total_steps:
                metrics, taken = self.epoch(state.epoch, state.step, bar)
                state.epoch += 1
                state.step += taken
                metrics["seconds"] = round(time.perf_counter() - started, 3)
                state.last_metrics = metrics
                if cfg.schedule == "pebble" and metrics["train_acc"] is not None \
                        and metrics["train_acc"] > cfg.early_stop_acc and state.step >= min_steps:
                    state.stopped = f"early stop: training accuracy {metrics['train_acc']:.4f} > {cfg.early_stop_acc}"
                    if state.epoch % cfg.metrics_every:  # the last epoch always has its metrics
                        metrics.update({**self.validate(), **self.memorisation()})
                elif state.step >= plan.total_steps:
                    state.stopped = f"step budget reached ({plan.total_steps} steps)"
                if after_epoch is not None:
                    after_epoch(metrics, state)
        finally:
            bar.close()
        return time.perf_counter() - started

    # -- checkpoints
    def checkpoint(self, state: State) -> dict[str, Any]:
        """Everything needed to continue at the next epoch boundary (reward_learning.run saves it)."""
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "order": self.order.current, "state": asdict(state), "in_dim": self.model.in_dim,
                "rng": {k: g.bit_generator.state for k, g in self.rngs.items()}}

    def restore(self, saved: dict[str, Any], state: State, path: Path) -> None:
        """Continue from a ``checkpoint`` read back from ``path`` (named in errors)."""
        from prefdata.common.checkpoint import check_tree

        check_tree(saved, {"model": dict, "optimizer": dict, "rng": dict, "in_dim": int,
                           "state": {"epoch": (int, 0, self.plan.epochs), "step": (int, 0, self.plan.total_steps)}}, path)
        model = self.model
        if int(saved.get("in_dim", -1)) != model.in_dim:
            raise PrefDataError(f"{path}: checkpoint input size {saved.get('in_dim')} does not match the dataset's "
                                f"obs_dim + act_dim = {model.in_dim}")
        weights, own = saved["model"], model.state_dict()
        if set(weights) != set(own) or any(weights[k].shape != own[k].shape for k in own):
            raise PrefDataError(f"{path}: checkpoint weight shapes do not match this run's model")
        model.load_state_dict(weights)
        self.optimizer.load_state_dict(saved["optimizer"])
        self.order.current = saved["order"]
        s = saved["state"]
        state.epoch, state.step = int(s["epoch"]), int(s["step"])
        state.stopped, state.last_metrics = s["stopped"], s["last_metrics"]
        state.method_state = s.get("method_state", {})
        for name, g in saved["rng"].items():
            self.rngs[name].bit_generator.state = g

    # -- one step
    def _peers(self, x: torch.Tensor) -> torch.Tensor:
        """Member (m + 1) mod M's rewards on member m's rows, every m at once. x: (M, R, D) -> (M, R)."""
        return self.model(x.roll(1, dims=0)).roll(-1, dims=0)

    def step(self, idx: torch.Tensor, lam: torch.Tensor | None, perm: torch.Tensor | None) -> torch.Tensor:
        """One Adam step. idx: (M, b) pair indices; lam: (M, 1 or b), perm: (M, b) or None.
        Returns (3,) tensor: summed member loss, correct, counted (no host sync)."""
        members, b = self.config.members, idx.shape[1]
        n_labelled = 2 * b if self.mixup.enabled and self.mixup.mode == "both" else b
        draws = self.method.draw(members, b, n_labelled)
        start = self.train_start[idx]  # (M, b, 2)
        y = self.train_label[idx]  # (M, b, 2)
        if self.batched:
            loss, own = member_loss(self.method, self.mixup.mode, self.model, self._peers, idx, self.gather(start), y,
                                    lam, perm, draws)
            correct, counted = correct_and_counted(own, y)
            loss = loss.sum()
            loss.backward()
            stats = torch.stack([loss.detach(), correct.sum(), counted.sum()])
        else:
            stats = torch.zeros(3, device=self.device)
            for m in range(members):
                loss_m, own = member_loss(
                    self.method, self.mixup.mode, functools.partial(self.model.member, m),
                    functools.partial(self.model.member, (m + 1) % members), idx[m], self.gather(start[m]), y[m],
                    None if lam is None else lam[m], None if perm is None else perm[m], tuple(d[m] for d in draws))
                correct, counted = correct_and_counted(own, y[m])
                loss_m.backward()
                stats += torch.stack([loss_m.detach(), correct, counted])
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        return stats

    # -- one epoch
    def epoch(self, epoch: int, first_step: int, bar: Any = None) -> tuple[dict, int]:
        """Train one epoch (or what is left of the step budget). Returns (metrics, steps taken).
        Raises Diverged (nothing of the epoch kept) on a non-finite loss or weight."""
        cfg, plan, rngs = self.config, self.plan, self.rngs
        self.method.start_epoch(epoch, self.method_state)
        steps = plan.steps_in(epoch)
        order = torch.from_numpy(self.order.epoch(plan.steps_per_epoch, rngs["order"])).to(self.device)
        sizes = [min(cfg.batch, order.shape[1] - k * cfg.batch) for k in range(plan.steps_per_epoch)]
        mixup = self.mixup
        if mixup.adapt != "none":
            mixup = replace(mixup, beta=self.method_state.setdefault("mixup_beta", mixup.beta))
        mixing = self._draw_mixing(mixup, sizes, rngs["mixup"]) if mixup.enabled else None
        stats = torch.zeros(3, device=self.device)
        steps = min(steps, plan.total_steps - first_step)
        for k in range(steps):
            idx = order[:, k * cfg.batch:k * cfg.batch + sizes[k]]
            lam, perm = (None, None) if mixing is None else mixing[k]
            stats += self.step(idx, lam, perm)
            if bar is not None:
                bar.update(1)
        loss, correct, counted = stats.tolist()
        self._check_finite(epoch, loss)
        metrics = {"epoch": epoch + 1, "step": first_step + steps,
                   "train_loss": loss / max(steps, 1) / cfg.members,
                   "train_acc": correct / counted if counted else None}
        measure = first_step + steps >= plan.total_steps or (epoch + 1) % cfg.metrics_every == 0
        metrics.update(self.validate() if measure or mixup.adapt != "none" else dict.fromkeys(VAL_KEYS))
        metrics.update(self.memorisation() if measure else dict.fromkeys(MEMO_KEYS))
        self.method.end_epoch(metrics, self.method_state)
        if mixup.adapt != "none":
            metrics["mixup_beta"] = mixup.beta
            self.method_state["mixup_beta"] = self.mixup.adapted_beta(mixup.beta_value, metrics["val_conf"], metrics["val_acc"])
        return metrics, steps

    def _check_finite(self, epoch: int, loss: float) -> None:
        bad = "loss" if not math.isfinite(loss) else next(
            (name for name, p in self.model.named_parameters() if not bool(torch.isfinite(p).all())), None)
        if bad is not None:
            what = "the training loss" if bad == "loss" else f"weight {bad}"
            raise Diverged(f"training diverged in epoch {epoch + 1}: {what} is not finite (NaN or infinite); "
                           f"lower --lr (now {self.config.lr:g})")

    def _draw_mixing(self, mixup: MixupSpec, sizes: list[int],
                     rng: np.random.Generator) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """All of an epoch's lambdas and shuffles, moved to the device at once: full batches in one
        draw, a short last batch (pebble schedule) in a second."""
        full = sum(1 for s in sizes if s == self.config.batch)
        out: list[tuple[torch.Tensor, torch.Tensor]] = []
        for count, size in ((full, self.config.batch), (len(sizes) - full, sizes[-1])):
            if count:
                lam, perm = draw_mixing(mixup, rng, count, self.config.members, size)
                lam_t, perm_t = torch.from_numpy(lam).to(self.device), torch.from_numpy(perm).to(self.device)
                out.extend((lam_t[k], perm_t[k]) for k in range(count))
        return out

    # -- validation
    @torch.no_grad()
    def member_logits(self, start: np.ndarray) -> torch.Tensor:
        """Every member's logits on pairs. start: (N, 2) -> (M, N, 2)."""
        chunks = []
        for a in range(0, len(start), VAL_CHUNK):
            x = self.gather(torch.from_numpy(start[a:a + VAL_CHUNK]).to(self.device))  # (c, 2, H, D)
            rows = x.reshape(-1, x.shape[-1])
            if self.batched:
                r = self.model(rows.expand(self.config.members, *rows.shape))
            else:
                r = self.model.all_members(rows, fused=True)
            chunks.append(segment_logits(r.reshape((self.config.members,) + x.shape[:-1])))
        return torch.cat(chunks, dim=1)

    def validate(self) -> dict:
        """Loss and accuracy on the validation pairs, against their labels and the oracle's, and
        ``val_conf``: the mean confidence max(p, 1 - p) of the ensemble-mean P(second preferred)."""
        if len(self.val) == 0:
            return {"val_loss": None, "val_acc": None, "val_oracle_acc": None, "val_conf": None}
        logits = self.member_logits(self.val.start)
        label = torch.from_numpy(self.val.label).to(self.device)
        oracle = torch.from_numpy(self.val.oracle).to(self.device)
        loss = soft_cross_entropy(logits, label).mean()
        p = preference_prob(logits).mean(0)  # ensemble-mean P(second preferred), (N,)
        scores = torch.stack([1 - p, p], dim=-1)
        out: dict[str, float | None] = {"val_loss": float(loss)}
        for name, target in (("val_acc", label), ("val_oracle_acc", oracle)):
            correct, counted = correct_and_counted(scores, target)
            out[name] = float(correct / counted) if counted > 0 else None
        out["val_conf"] = float(torch.maximum(p, 1 - p).mean())
        return out

    def memorisation(self) -> dict:
        """How far the ensemble fits the noise: ``memorized_frac`` is the share of the corrupted
        training pairs with a strict label (of at most MEMO_MAX_PAIRS evenly spaced pairs) where the
        ensemble-mean prediction agrees with the given (corrupted) label; ``train_acc_clean`` the
        agreement on the uncorrupted ones, estimated on at most MEMO_CLEAN_PAIRS of them (evenly
        spaced). None where the dataset has no corrupted flags."""
        if self.train_corrupted is None:
            return {"memorized_frac": None, "train_acc_clean": None}
        n = len(self.train)
        rows = np.unique(np.linspace(0, n - 1, min(n, MEMO_MAX_PAIRS)).round().astype(np.int64))
        label = self.train.label[rows]
        strict = label[:, 1] != label[:, 0]
        assert self.train.corrupted is not None, "train_corrupted is made from it"
        corrupted = self.train.corrupted[rows]
        bad, good = rows[strict & corrupted], rows[strict & ~corrupted]
        good = good[np.unique(np.linspace(0, len(good) - 1, min(len(good), MEMO_CLEAN_PAIRS)).round().astype(np.int64))]
        out: dict[str, float | None] = {}
        for name, chosen in (("memorized_frac", bad), ("train_acc_clean", good)):
            if len(chosen) == 0:
                out[name] = None
                continue
            p = preference_prob(self.member_logits(self.train.start[chosen])).mean(0)
            y = self.train_label[chosen]
            out[name] = float(((p > 0.5) == (y[:, 1] > y[:, 0])).sum()) / len(chosen)
        return out


def _streams(seed: int) -> dict[str, np.random.Generator]:
    names = ("split", "init", "order", "mixup", "surf")
    return {n: np.random.default_rng(s) for n, s in zip(names, np.random.SeedSequence(seed).spawn(len(names)))}


def train(dataset_path: str | os.PathLike, config: TrainConfig, out_dir: str | os.PathLike, resume: bool = False,
          progress: bool = False, force: bool = False) -> Path:
    """Train a reward ensemble on a dataset and write the run folder ``out_dir``; return its path.

    ``resume``: continue a killed run from its last epoch checkpoint (the result equals the
    uninterrupted run's); a finished run is returned as is. ``force``: replace an existing folder.
    Until ``summary.json`` exists the folder is incomplete, and ``load`` refuses it.
    """
    out = Path(out_dir)
    device = resolve_device(config.device)
    rngs = _streams(config.seed)
    data = _read_data(dataset_path, config, rngs["split"])
    plan = make_plan(config, len(data.train))
    info = runs.run_info(config, data.mixup, data.info, plan, len(data.train), len(data.val))
    method = config.new_method()
    method.prepare(data.info, data.pool_offsets)
    info["method"] = {"name": method.name, **method.settings()}
    if method.name == "surf":
        info["surf"] = method.settings()
    if runs.prepare_folder(out, info, resume=resume, force=force) == "done":
        return out
    with torch_settings(config.threads, device):
        gen = torch.Generator().manual_seed(int(rngs["init"].integers(2**63)))
        model = RewardEnsemble(data.features.shape[1], config.hidden, config.layers, config.members)
        model.reset_parameters(gen)
        model.to(device)
        gather = SegmentGather(data.features, data.info["segment_length"], device)
        trainer = Trainer(config, data.mixup, gather, data.train, data.val, model, device, method, rngs)
        del data  # on cuda the host copies can go; on cpu the tensors share their memory
        state = State()
        if runs.has_checkpoint(out):
            trainer.restore(runs.load_checkpoint(out), state, runs.checkpoint_path(out))
            runs.keep_metrics(out, state.epoch)

        def after_epoch(metrics: dict, state: State) -> None:
            runs.append_metrics(out, metrics)
            runs.save_checkpoint(out, trainer.checkpoint(state))
            if config.save_every and state.epoch % config.save_every == 0:
                runs.save_snapshot(out, trainer.model, state.epoch)

        seconds = trainer.fit(state, after_epoch, progress)
        runs.finish(out, model, state, seconds)
    return out


@dataclass
class RunData:
    """What training needs of the dataset; the dataset object itself (and its cached tables) is
    released once this is built. features: (S, obs_dim + act_dim) float32 pool steps."""

    train: LabelledPairs
    val: LabelledPairs
    features: np.ndarray
    mixup: MixupSpec
    info: dict
    """Dataset identity for config.json: path, sha256, sizes, dims, domain, env, env_id, teacher."""
    pool_offsets: np.ndarray
    """(E + 1,) int64 episode offsets into ``features`` (SURF draws unlabelled segments inside episodes)."""


def _read_data(dataset_path: str | os.PathLike, config: TrainConfig, split_rng: np.random.Generator) -> RunData:
    """Read and check the dataset; errors about its contents name the file."""
    with naming(dataset_path):
        return _read_checked(dataset_path, config, split_rng)


def _read_checked(dataset_path: str | os.PathLike, config: TrainConfig, split_rng: np.random.Generator) -> RunData:
    with load_dataset(dataset_path) as ds:
        mixup = config.mixup_spec.resolve(str(ds.attrs.get("domain", "")))
        pairs = read_pairs(ds, config.annotators)
        train_pairs, val_pairs = split_validation(pairs, config.val_fraction, config.val_max_pairs, split_rng)
        features = np.concatenate([ds.pool.obs, ds.pool.act], axis=1)
        info = {"path": str(ds.path.resolve()), "sha256": file_hash(ds.path), "n_pairs": len(ds),
                "obs_dim": ds.obs_dim, "act_dim": ds.act_dim, "segment_length": ds.segment_length,
                "domain": ds.attrs.get("domain"), "env": ds.attrs.get("env"), "env_id": ds.attrs.get("env_id"),
                "teacher": ds.attrs.get("teacher")}
        offsets = ds.pool.offsets
    return RunData(train_pairs, val_pairs, features, mixup, info, offsets)
