"""``prefdata train-policy``: train SAC on a task's true reward and keep snapshots from random to best.

Run folder layout::

    DIR/config.json                the resolved TrainPolicyConfig (with the SAC config)
    DIR/train.log                  one line per evaluation and checkpoint
    DIR/snapshots.json             every snapshot: file, train step, eval return / success
    DIR/snapshots/ENV-stepN.safetensors   actor weights (see prefdata.policy)
    DIR/checkpoint.safetensors     the full training state, rewritten at episode ends (pickle-free:
                                   prefdata.common.checkpoint)
    DIR/agent.safetensors          the same without the replay buffer (a few MB: small enough to keep
                                   with the run's snapshots and carry to another machine)
    DIR/.prefdata-run, INCOMPLETE, summary.json   the run folder's marker and state (prefdata.common.runfolder)

Resuming: the checkpoint holds actor, critics, targets, temperature, the three optimisers, the whole
replay buffer, the numpy and torch RNG states and the episode counter. It is written only at episode
boundaries and every episode's simulator seed is a function of (seed, episode index), so a run that
is killed and resumed continues exactly as the uninterrupted run would (on the same machine).

Warm start (``--resume --warm-start``): where only ``agent.safetensors`` survived (the replay buffer
is too large to carry between machines: about 170 MB per million cheetah steps), the agent, its
optimisers, counters and snapshots continue from it with an EMPTY replay buffer, refilled by the
current policy for ``random_steps`` steps before updates resume. That is a continuation of training,
not the uninterrupted run; the log and the summary record every warm start.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from prefdata.common.checkpoint import load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.common.machine import cpu_name
from prefdata.common.runfolder import SUMMARY, RunFolder, read_json, settings_that_differ, write_json

if TYPE_CHECKING:  # prefdata.rl.agent imports torch, which the other commands should not pay for
    from prefdata.rl.agent import SACConfig

CHECKPOINT_VERSION = 2
"""2: the fast agent (prefdata.rl.agent: stacked critics, one optimiser for actor and temperature)."""
KIND = "train-policy"
NOTE = "training has not finished; rerun the same `prefdata train-policy` command to continue"
CHECKPOINT, PICKLE_CHECKPOINT, AGENT = "checkpoint.safetensors", "checkpoint.pt", "agent.safetensors"
FILES = ("config.json", "train.log", "snapshots.json", "snapshots", "random_baseline.json", CHECKPOINT,
         PICKLE_CHECKPOINT, AGENT)
# Settings a resumed run may change: they decide when to stop or save, not what is learned.
_MAY_CHANGE = {"steps", "pause_after", "checkpoint_every", "out"}


@dataclass
class TrainPolicyConfig:
    """One SAC training run on a task's true reward."""

    env: str = "walker"
    """Task: short name or full id (see prefdata.envs)."""
    steps: int = 50_000
    """Environment steps in total (one gradient update per step after ``random_steps``)."""
    out: str = "runs/policy"
    """Run folder (created; an existing run there is continued only with --resume)."""
    seed: int = 0
    """Seed of the weights, the exploration noise, the replay sampling and the episodes."""
    sac: SACConfig | None = None
    """The agent's hyperparameters (default: the ``cpu`` preset)."""
    random_steps: int = 1000
    """Uniform-random actions before learning starts (PEBBLE: 1000)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity in transitions."""
    n_snapshots: int = 10
    """Snapshots at evenly spaced steps from 0 (the untrained actor) to ``steps``."""
    eval_episodes: int = 5
    """Deterministic evaluation episodes per snapshot (and for the random-policy baseline)."""
    checkpoint_every: int = 5000
    """Write the resumable checkpoint at the first episode end after every this many steps."""
    pause_after: int | None = None
    """Stop (with a checkpoint, as a clean kill) after this many steps in this invocation; rerun with --resume to go on."""

    def __post_init__(self) -> None:
        from prefdata.rl.agent import SACConfig

        if self.sac is None:
            self.sac = SACConfig()
        if self.steps < 1 or self.n_snapshots < 1 or self.eval_episodes < 1 or self.random_steps < 0:
            raise PrefDataError("train-policy: steps, snapshots and eval episodes must be >= 1")


def snapshot_steps(config: TrainPolicyConfig, episode_length: int) -> list[int]:
    """Steps (episode boundaries) at which snapshots are taken, 0 and the last included."""
    n_episodes = -(-config.steps // episode_length)
    marks = np.linspace(0, n_episodes, config.n_snapshots).round().astype(int)
    return sorted({int(m) * episode_length for m in marks})


class Run:
    """A run folder: its log, its snapshot index and its checkpoint."""

    def __init__(self, config: TrainPolicyConfig):
        self.config = config
        self.dir = Path(config.out)
        self.folder = RunFolder(self.dir, KIND, FILES)
        self.folder.check_is_folder()
        if self.folder.is_empty():
            self.folder.create(NOTE)
        else:
            self.folder.check_resumable()
        self.log_path = self.dir / "train.log"

    def log(self, message: str) -> None:
        self.folder.append("train.log", f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {message}\n")

    def write_json(self, name: str, obj) -> None:
        write_json(self.dir / name, obj)

    @property
    def checkpoint_path(self) -> Path:
        return self.dir / CHECKPOINT

    def save_checkpoint(self, state: dict) -> None:
        save_state(self.checkpoint_path, state)

    def load_checkpoint(self, warm_start: bool = False) -> dict | None:
        if warm_start:
            if self.checkpoint_path.exists():
                raise PrefDataError(f"--warm-start: {self.checkpoint_path} is there, so the run can continue exactly; "
                                    "resume with --resume alone")
            if not (self.dir / AGENT).exists():
                raise PrefDataError(f"--warm-start: {self.dir / AGENT} is missing, so there is no agent to continue")
            return self._read(self.dir / AGENT)
        if not self.checkpoint_path.exists():
            if (self.dir / PICKLE_CHECKPOINT).exists():
                raise PrefDataError(f"{self.dir / PICKLE_CHECKPOINT} is a pickle checkpoint of an older version, "
                                    "which is never loaded (it could run code); start over in another --out")
            return None
        return self._read(self.checkpoint_path)

    def _read(self, path: Path) -> dict:
        try:
            state = load_state(path)
        except PrefDataError as e:
            raise PrefDataError(f"{e}; delete it to start the run over") from None
        if not isinstance(state, dict) or not isinstance(state.get("version"), int):
            raise PrefDataError(f"checkpoint {path} is not a prefdata train-policy checkpoint")
        if state["version"] != CHECKPOINT_VERSION:
            raise PrefDataError(f"checkpoint {path} was written by another version of prefdata "
                                f"(checkpoint version {state['version']}, this one reads {CHECKPOINT_VERSION}); "
                                "its snapshots stay usable; continue training in another --out")
        return state


def train(config: TrainPolicyConfig, progress: bool = False, warm_start: bool = False) -> Path:  # noqa: C901 (the run from set-up to finish, its steps local closures over one state)
    """Train (or resume, or with ``warm_start`` continue from the agent alone) the run in
    ``config.out``; returns the run folder."""
    import torch
    from tqdm import tqdm

    from prefdata.envs import make_env
    from prefdata.policy import NumpyPolicy, save_snapshot
    from prefdata.rl.agent import SACAgent
    from prefdata.rl.buffer import ReplayBuffer
    from prefdata.rl.evaluation import deterministic, evaluate
    from prefdata.rl.loop import OffPolicyLoop
    from prefdata.rollouts import random_behaviour

    torch.set_num_threads(1)
    sac = config.sac
    assert sac is not None  # __post_init__ fills it in
    env = make_env(config.env)
    spec = env.spec
    T = spec.episode_length
    run = Run(config)
    resolved = {**asdict(config), "env": spec.name, "env_id": spec.env_id, "sac": sac.to_dict()}
    if (run.dir / "config.json").exists():
        diff = settings_that_differ(read_json(run.dir / "config.json"), resolved, _MAY_CHANGE)
        if diff:
            raise PrefDataError(f"{run.dir} holds a run with another configuration ({', '.join(diff)} differ); "
                                "use another --out")
    run.write_json("config.json", resolved)

    agent = SACAgent(env.obs_dim, env.act_dim, sac, seed=config.seed)
    buffer = ReplayBuffer(min(config.buffer_size, config.steps + T), env.obs_dim, env.act_dim)
    # One generator for the random actions and the replay sampling (its state is checkpointed).
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0]))

    class Loop(OffPolicyLoop):
        def act(self, obs):
            return agent.act(obs)

        def record(self, obs, act, reward, success, next_obs):
            buffer.add(obs, act, reward, next_obs, False)
            bar.update(1)

        def update(self):
            agent.update(buffer.sample(sac.batch_size, rng))

    loop = Loop(env, config.seed, config.random_steps, rng)
    marks = snapshot_steps(config, T)
    snapshots: list[dict] = []
    wall_before = 0.0
    warm_starts: list[int] = []
    state = run.load_checkpoint(warm_start)
    if state is not None:
        from prefdata.common.checkpoint import check_same_shapes, check_tree

        source = run.dir / AGENT if warm_start else run.checkpoint_path
        check_tree(state, {"agent": dict, **({} if warm_start else {"buffer": dict}), "rng": dict, "snapshots": list,
                           "obs_dim": int, "act_dim": int, "step": (int, 0, None), "episode": (int, 0, None)}, source)
        if state["obs_dim"] != env.obs_dim or state["act_dim"] != env.act_dim:
            raise PrefDataError(f"checkpoint {source} does not match {spec.name}'s dims")
        # The networks' tensors, against this run's agent (its optimisers' state exists only after a step).
        own = agent.state_dict()
        nets = ("actor", "critic", "critic_target")
        check_tree(state["agent"], {k: dict for k in nets}, source, "agent")
        check_same_shapes({k: state["agent"][k] for k in nets}, {k: own[k] for k in nets}, source, "agent")
        agent.load_state_dict(state["agent"])
        warm_starts = list(state.get("warm_starts", []))
        if warm_start:
            loop.updates_from = state["step"] + config.random_steps
            warm_starts.append(int(state["step"]))
            run.log(f"warm start at step {state['step']} from {AGENT}: empty replay buffer, {config.random_steps} "
                    "steps of the current policy before updates resume (a continuation, not the uninterrupted run) "
                    f"on {cpu_name()}")
        else:
            buffer.load_arrays(state["buffer"])
            run.log(f"resumed at step {state['step']} (episode {state['episode']}) on {cpu_name()}")
        rng.bit_generator.state = state["rng"]
        loop.step, loop.episode, snapshots = state["step"], state["episode"], state["snapshots"]
        wall_before = float(state.get("wall_s", 0.0))
    else:
        baseline, _ = evaluate(env, random_behaviour(env.act_dim), config.eval_episodes, config.seed)
        run.write_json("random_baseline.json", baseline)
        run.log(f"start {spec.env_id}: obs_dim {env.obs_dim} act_dim {env.act_dim}; random policy: "
                f"return {baseline['return_mean']:.1f} success {baseline['success_rate']:.2f}; on {cpu_name()}")

    def take_snapshot() -> None:
        step = loop.step
        arrays = agent.actor_arrays()
        policy = NumpyPolicy.from_arrays(f"{spec.name}-step{step}", arrays, env.obs_dim, env.act_dim,
                                         sac.log_std_min, sac.log_std_max)
        result, _ = evaluate(env, deterministic(policy.name, policy.act), config.eval_episodes, config.seed)
        name = f"{spec.name}-step{step}.safetensors"
        meta = {"env": spec.name, "env_id": spec.env_id, "obs_dim": env.obs_dim, "act_dim": env.act_dim,
                "hidden": list(sac.hidden), "train_step": step, "seed": config.seed,
                "eval_return": result["return_mean"], "eval_return_std": result["return_std"],
                "eval_success": result["success_rate"], "eval_episodes": result["episodes"],
                "log_std_min": sac.log_std_min, "log_std_max": sac.log_std_max}
        save_snapshot(run.dir / "snapshots" / name, arrays, meta)
        snapshots.append({"file": f"snapshots/{name}", **meta})
        run.write_json("snapshots.json", snapshots)
        run.log(f"snapshot step {step}: return {result['return_mean']:.1f} +- {result['return_std']:.1f} "
                f"success {result['success_rate']:.2f}")

    run.folder.mark_incomplete(NOTE)
    (run.dir / SUMMARY).unlink(missing_ok=True)  # a finished run extended to more steps is unfinished again
    last_checkpoint = loop.step
    paused = False
    bar = tqdm(total=marks[-1], initial=loop.step, disable=not progress, unit="step", desc=f"train {spec.name}")
    started = time.perf_counter()
    steps_at_start = loop.step
    if 0 in marks and not snapshots:
        take_snapshot()
    while loop.step < marks[-1]:
        episode_return, _ = loop.run_episode(marks[-1])
        step = loop.step
        bar.set_postfix(ret=f"{episode_return:.0f}")
        # Snapshot before the checkpoint, so that a resumed run never evaluates the same step twice.
        if step in marks:
            take_snapshot()
        pause = config.pause_after is not None and step - steps_at_start >= config.pause_after
        if step - last_checkpoint >= config.checkpoint_every or step >= marks[-1] or pause:
            agent_state = {"version": CHECKPOINT_VERSION, "env": spec.name, "obs_dim": env.obs_dim,
                           "act_dim": env.act_dim, "agent": agent.state_dict(), "rng": rng.bit_generator.state,
                           "step": step, "episode": loop.episode, "snapshots": list(snapshots),
                           "wall_s": wall_before + time.perf_counter() - started, "warm_starts": warm_starts}
            save_state(run.dir / AGENT, agent_state)
            run.save_checkpoint({**agent_state, "buffer": buffer.arrays()})
            last_checkpoint = step
            rate = (step - steps_at_start) / (time.perf_counter() - started)
            metrics = ", ".join(f"{k} {v:.3g}" for k, v in agent.metrics().items())
            wall = wall_before + time.perf_counter() - started
            run.log(f"checkpoint step {step} episode {loop.episode}: train return {episode_return:.1f}, "
                    f"{rate:.1f} steps/s, wall {wall:.0f} s in all" + (f"; {metrics}" if metrics else ""))
        if pause:
            run.log(f"paused at step {step}")
            paused = True
            break
    bar.close()
    if not paused:
        run.folder.finish({"done": True, "steps": loop.step, "episodes": loop.episode, "snapshots": len(snapshots),
                           "warm_starts": warm_starts,
                           "wall_s": round(wall_before + time.perf_counter() - started, 1), "cpu": cpu_name()})
    return run.dir


def register(sub: argparse._SubParsersAction) -> None:
    from prefdata.common.cli import example, positive_int
    from prefdata.common.options import add_config_options, nonneg_int, widths

    p = sub.add_parser("train-policy", help="train SAC on a task's true reward and save snapshots",
                       description="Train SAC on an env's true reward, saving actor snapshots (with their "
                                   "evaluated return / success) at evenly spaced steps. A killed run continues "
                                   "from its checkpoint with --resume.",
                       epilog=example("prefdata train-policy --env walker --steps 50000 --out runs/policy-walker"))
    names = add_config_options(p, TrainPolicyConfig, skip=("sac",), required=("env", "out"), order=("env", "out"),
                               kinds={"random_steps": nonneg_int}, flags={"n_snapshots": "--snapshots"},
                               metavars={"env": "ENV", "out": "DIR"})
    p.add_argument("--sac", default="cpu", metavar="PRESET",
                   help="SAC preset: cpu (256x256, batch 256), small (128x128, batch 256; the zoo), or the "
                        "paper's Table 1 settings paper-dmc, paper-quadruped, paper-metaworld (default: %(default)s)")
    p.add_argument("--sac-hidden", type=widths, default=None, metavar="W,W", help="override the preset's hidden "
                   "layer widths, e.g. 256,256")
    p.add_argument("--hidden", type=widths, dest="sac_hidden", help=argparse.SUPPRESS)
    p.add_argument("--sac-batch", type=positive_int, default=None, metavar="N", help="override the preset's batch size")
    p.add_argument("--batch-size", type=positive_int, dest="sac_batch", help=argparse.SUPPRESS)
    p.add_argument("--resume", action="store_true", help="continue the run already in --out from its checkpoint")
    p.add_argument("--warm-start", action="store_true",
                   help="with --resume, where only agent.safetensors survived: continue the agent with an empty "
                        "replay buffer (refilled by the policy first; not the uninterrupted run)")
    p.add_argument("--json", action="store_true", help="print the snapshot index as JSON at the end")
    p.set_defaults(func=_cmd, config_fields=names)


def _cmd(args: argparse.Namespace) -> int:
    from prefdata.common.cli import print_json
    from prefdata.common.options import config_values
    from prefdata.common.outputs import check_output_folder
    from prefdata.rl.agent import sac_preset

    out = check_output_folder(args.out)
    if (out / "config.json").exists() and not args.resume:
        raise PrefDataError(f"{out} already holds a train-policy run; pass --resume to continue it, or choose "
                            "another --out")
    if args.warm_start and not args.resume:
        raise PrefDataError("--warm-start continues a run: give --resume too")
    if args.resume and not (out / "config.json").exists():
        raise PrefDataError(f"--resume: {out} holds no train-policy run to continue")
    sac = sac_preset(args.sac)
    if args.sac_hidden:
        sac.hidden = args.sac_hidden
    if args.sac_batch:
        sac.batch_size = args.sac_batch
    sac.__post_init__()
    config = TrainPolicyConfig(**config_values(args, args.config_fields), sac=sac)
    run_dir = train(config, progress=not args.json, warm_start=args.warm_start)
    snapshots = json.loads((run_dir / "snapshots.json").read_text())
    if args.json:
        print_json(snapshots)
    else:
        for s in snapshots:
            print(f"{s['file']}: step {s['train_step']} return {s['eval_return']:.1f} success {s['eval_success']:.2f}")
    return 0
