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

``PolicyTraining`` fills in the steps of the run pattern every training command shares
(``prefdata.rl.run``: folder, resume, the step loop with its evaluations and checkpoints, pause, summary):
a unit is an episode of the environment loop, an evaluation a snapshot.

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

from prefdata.common.checkpoint import check_same_shapes, check_tree, save_state
from prefdata.common.errors import PrefDataError
from prefdata.common.machine import cpu_name
from prefdata.common.runfolder import write_json
from prefdata.rl.loop import OffPolicyLoop
from prefdata.rl.run import TrainingRun, torch_threads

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
    compile: bool = False
    """Run the agent's gradient functions as torch.compile (inductor) graphs: about 1.2x the updates a second
    where the update is overhead-bound (docs/performance.md), after 15-60 s of compilation; the same
    arithmetic rounded differently, so not an eager run's bits (the same command still gives the same
    bytes on the same machine)."""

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


def resolved_config(config: TrainPolicyConfig) -> dict:
    """What config.json holds: the config with the task's names and the SAC settings spelled out."""
    from prefdata.envs import env_spec

    assert config.sac is not None  # __post_init__ fills it in
    spec = env_spec(config.env)
    d = {**asdict(config), "env": spec.name, "env_id": spec.env_id, "sac": config.sac.to_dict()}
    if not config.compile:  # an eager run's config (its identity) is what it was before the option existed
        d.pop("compile")
    return d


class PolicyTraining(TrainingRun, OffPolicyLoop):
    """One train-policy run on the shared run pattern (``prefdata.rl.run``) and environment loop
    (``prefdata.rl.loop``): a unit is an episode, an evaluation is a snapshot at ``snapshot_steps``."""

    kind, files, note, checkpoint_version = KIND, FILES, NOTE, CHECKPOINT_VERSION
    restart = "its snapshots stay usable; continue training in another --out"
    pickle_checkpoint, log_file = PICKLE_CHECKPOINT, "train.log"

    def __init__(self, config: TrainPolicyConfig, progress: bool = False, warm_start: bool = False):
        from prefdata.envs import make_env
        from prefdata.rl.agent import SACAgent
        from prefdata.rl.buffer import ReplayBuffer

        assert config.sac is not None  # __post_init__ fills it in
        self.config, self.sac, self.warm_start = config, config.sac, warm_start
        env = make_env(config.env)
        self.spec = env.spec
        self.agent = SACAgent(env.obs_dim, env.act_dim, self.sac, seed=config.seed, compile=config.compile)
        self.buffer = ReplayBuffer(min(config.buffer_size, config.steps + self.spec.episode_length), env.obs_dim,
                                   env.act_dim)
        # One generator for the random actions and the replay sampling (its state is checkpointed).
        self.rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0]))
        OffPolicyLoop.__init__(self, env, config.seed, config.random_steps, self.rng)
        self.marks = snapshot_steps(config, self.T)
        TrainingRun.__init__(self, config.out, total=self.marks[-1], checkpoint_every=config.checkpoint_every,
                             pause_after=config.pause_after, progress=progress, title=f"train {self.spec.name}")
        self.snapshots: list[dict] = []
        self.warm_starts: list[int] = []
        self.last_return = 0.0

    # -- the environment loop's steps
    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs)

    def record(self, obs: np.ndarray, act: np.ndarray, reward: float, success: bool, next_obs: np.ndarray) -> None:
        self.buffer.add(obs, act, reward, next_obs, False)

    def update(self) -> None:
        self.agent.update(self.buffer.sample(self.sac.batch_size, self.rng))

    # -- the run's
    @property
    def position(self) -> int:
        return self.step

    def advance(self) -> None:
        self.last_return, _ = self.run_episode(self.total)
        self.show(ret=f"{self.last_return:.0f}")

    def evaluation_due(self) -> bool:
        return self.step in self.marks and not self.evaluated()

    def evaluated(self) -> bool:
        return bool(self.snapshots) and self.snapshots[-1]["train_step"] == self.step

    def evaluate(self) -> None:
        """A snapshot of the actor, evaluated, saved and listed in snapshots.json."""
        from prefdata.policy import NumpyPolicy, save_snapshot
        from prefdata.rl.evaluation import deterministic, evaluate

        c, sac, spec, env = self.config, self.sac, self.spec, self.env
        arrays = self.agent.actor_arrays()
        policy = NumpyPolicy.from_arrays(f"{spec.name}-step{self.step}", arrays, env.obs_dim, env.act_dim,
                                         sac.log_std_min, sac.log_std_max)
        result, _ = evaluate(env, deterministic(policy.name, policy.act), c.eval_episodes, c.seed)
        name = f"{spec.name}-step{self.step}.safetensors"
        meta = {"env": spec.name, "env_id": spec.env_id, "obs_dim": env.obs_dim, "act_dim": env.act_dim,
                "hidden": list(sac.hidden), "train_step": self.step, "seed": c.seed,
                "eval_return": result["return_mean"], "eval_return_std": result["return_std"],
                "eval_success": result["success_rate"], "eval_episodes": result["episodes"],
                "log_std_min": sac.log_std_min, "log_std_max": sac.log_std_max}
        save_snapshot(self.folder / "snapshots" / name, arrays, meta)
        self.snapshots.append({"file": f"snapshots/{name}", **meta})
        write_json(self.folder / "snapshots.json", self.snapshots)
        self.log(f"snapshot step {self.step}: return {result['return_mean']:.1f} +- {result['return_std']:.1f} "
                 f"success {result['success_rate']:.2f}")

    def start(self) -> None:
        """The random policy's baseline, then the untrained actor's snapshot (step 0, the first mark)."""
        from prefdata.rl.evaluation import evaluate
        from prefdata.rollouts import random_behaviour

        env = self.env
        baseline, _ = evaluate(env, random_behaviour(env.act_dim), self.config.eval_episodes, self.config.seed)
        write_json(self.folder / "random_baseline.json", baseline)
        self.log(f"start {self.spec.env_id}: obs_dim {env.obs_dim} act_dim {env.act_dim}; random policy: "
                 f"return {baseline['return_mean']:.1f} success {baseline['success_rate']:.2f}; on {cpu_name()}")
        self.evaluate()

    def state(self) -> dict:
        return {**self._agent_state(), "buffer": self.buffer.arrays()}

    def _agent_state(self) -> dict:
        """The checkpoint without the replay buffer: what agent.safetensors holds."""
        return {"env": self.spec.name, "obs_dim": self.env.obs_dim, "act_dim": self.env.act_dim,
                "agent": self.agent.state_dict(), "rng": self.rng.bit_generator.state, "step": self.step,
                "episode": self.episode, "snapshots": list(self.snapshots), "warm_starts": self.warm_starts}

    def checkpointed(self, state: dict) -> None:
        save_state(self.folder / AGENT, {k: v for k, v in state.items() if k != "buffer"})
        metrics = ", ".join(f"{k} {v:.3g}" for k, v in self.agent.metrics().items())
        wall = self.wall_s()
        self.log(f"checkpoint step {self.step} episode {self.episode}: train return {self.last_return:.1f}, "
                 f"{self.step_rate():.1f} steps/s, wall {wall:.0f} s in all" + (f"; {metrics}" if metrics else ""))

    def step_rate(self) -> float:
        """Environment steps per second in this invocation."""
        return (self.step - self.first_position) / (time.perf_counter() - self._started)

    def restore(self, state: dict, source: Path) -> None:
        """Continue from a checkpoint, or (warm start) from agent.safetensors with an empty buffer."""
        check_tree(state, {"agent": dict, **({} if self.warm_start else {"buffer": dict}), "rng": dict,
                           "snapshots": list, "obs_dim": int, "act_dim": int, "step": (int, 0, None),
                           "episode": (int, 0, None)}, source)
        if state["obs_dim"] != self.env.obs_dim or state["act_dim"] != self.env.act_dim:
            raise PrefDataError(f"checkpoint {source} does not match {self.spec.name}'s dims")
        # The networks' tensors, against this run's agent (its optimisers' state exists only after a step).
        own, nets = self.agent.state_dict(), ("actor", "critic", "critic_target")
        check_tree(state["agent"], {k: dict for k in nets}, source, "agent")
        check_same_shapes({k: state["agent"][k] for k in nets}, {k: own[k] for k in nets}, source, "agent")
        self.agent.load_state_dict(state["agent"])
        self.warm_starts = list(state.get("warm_starts", []))
        self.rng.bit_generator.state = state["rng"]
        self.step, self.episode, self.snapshots = state["step"], state["episode"], state["snapshots"]
        if self.warm_start:
            self.updates_from = self.step + self.random_steps
            self.warm_starts.append(int(self.step))
            self.log(f"warm start at step {self.step} from {AGENT}: empty replay buffer, {self.random_steps} "
                     "steps of the current policy before updates resume (a continuation, not the uninterrupted "
                     f"run) on {cpu_name()}")
        else:
            self.buffer.load_arrays(state["buffer"])
            self.log(f"resumed at step {self.step} (episode {self.episode}) on {cpu_name()}")

    def config_json(self) -> dict:
        return resolved_config(self.config)

    @classmethod
    def stored_identity(cls, stored: dict) -> dict:
        return {k: v for k, v in stored.items() if k not in _MAY_CHANGE}

    def summarize(self) -> dict:
        return {"done": True, "steps": self.step, "episodes": self.episode, "snapshots": len(self.snapshots),
                "warm_starts": self.warm_starts, "wall_s": round(self.wall_s(), 1), "cpu": cpu_name()}


def _warm_start_source(out: Path, checkpoint: Path | None) -> Path:
    """agent.safetensors, where only it survived (refused where the exact checkpoint is there)."""
    if checkpoint is not None:
        raise PrefDataError(f"--warm-start: {checkpoint} is there, so the run can continue exactly; "
                            "resume with --resume alone")
    if not (out / AGENT).exists():
        raise PrefDataError(f"--warm-start: {out / AGENT} is missing, so there is no agent to continue")
    return out / AGENT


def train(config: TrainPolicyConfig, progress: bool = False, warm_start: bool = False) -> Path:
    """Train (or resume, or with ``warm_start`` continue from the agent alone) the run in
    ``config.out``; returns the run folder."""
    resolved = resolved_config(config)
    out = Path(config.out)
    checkpoint = PolicyTraining.open(out, PolicyTraining.stored_identity(resolved), resume=True, force=False)
    if warm_start:
        checkpoint = _warm_start_source(out, checkpoint)
    with torch_threads(1):
        PolicyTraining(config, progress, warm_start).execute(checkpoint)
    return out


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
    from prefdata.common.runfolder import MARKER
    from prefdata.rl.agent import sac_preset

    out = check_output_folder(args.out)
    if (out / "config.json").exists() and not args.resume:
        raise PrefDataError(f"{out} already holds a train-policy run; pass --resume to continue it, or choose "
                            "another --out")
    if args.warm_start and not args.resume:
        raise PrefDataError("--warm-start continues a run: give --resume too")
    if args.resume and not (out / "config.json").exists() and not (out / MARKER).exists():
        # (a folder with the run marker and no config was stopped before the run began: it starts afresh)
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
