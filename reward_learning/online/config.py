"""What defines a ``pebble-finetune`` run: ``FinetuneConfig`` (every setting; its docstrings are the
command's --help) and the presets. Readable without PyTorch, so that ``pebble-finetune --help`` and its
refusals of a bad --out come at once; the checks that need the learners (the reward method, the
agent's method) import them when a config is made."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from prefdata.common.errors import PrefDataError
from prefdata.queries import QUERY_METHODS
from prefdata.teachers import parse_teacher
from reward_learning.mixup import parse_mixup

_MAY_CHANGE = {"steps", "pause_after", "checkpoint_every", "command"}
"""Settings a resumed run may change: when to stop or save, not what is learned."""


@dataclass
class FinetuneConfig:
    """One online run (``pebble-finetune --help``). Defaults are the CPU-sized preset 'cpu';
    ``preset('paper', env)`` gives the paper's settings (appendix C, Tables 1 and 2)."""

    env: str = "walker"
    """Task: a short name or full id of prefdata.envs (walker, cheetah, quadruped, door-open, ...)."""
    reward: str | None = None
    """A finished reward-train run folder to start from; None: from scratch, with PEBBLE's
    unsupervised pre-training and a fresh ensemble."""
    baseline: str = "none"
    """'none' (train on the learned reward) or 'sac' (train on the TRUE reward, same settings, no feedback)."""
    teacher: str = "mistake"
    """B-Pref teacher spec (prefdata.teachers): oracle, mistake, equal, skip, myopic, stochastic, key=value."""
    feedback: int = 200
    """Total queries the teacher may be asked (skipped ones count: the teacher was asked). 0 with a
    reward run: no query, the reward stays as the offline labels left it, relabelled at the sessions'
    steps as with labels (the ablation of the online reward updates)."""
    queries: int = 20
    """Queries per feedback session (the final feedback session takes what is left of the budget)."""
    interval: int = 5000
    """Environment steps between feedback sessions."""
    steps: int = 60000
    """Environment steps in total."""
    seed_steps: int = 1000
    """Uniform-random actions before any update (PEBBLE: 1000)."""
    unsup_steps: int = 4000
    """Unsupervised pre-training steps after the random ones, from scratch only (PEBBLE: 9000)."""
    mixup: str = "none"
    """Reward update: 'none' (PEBBLE) or an MCP spec, e.g. 'beta=8' (DMControl) or 'beta=0.5' (Meta-world)."""
    reward_method: str = "pebble"
    """The reward updates' learner, as reward-train --method: NAME[,key=value...] (pebble, smooth, gce, sce,
    forward with a given eps, coteach, rime, surf; docs/methods.md). Its state carries over sessions."""
    agent_method: str = "pebble"
    """The agent's use of the learned reward: 'pebble' (the ensemble mean), 'rune' (plus the ensemble's
    disagreement as an exploration bonus, reward_learning.online.rune) or 'mrn' (plus Meta-Reward-Net's bi-level
    reward updates, reward_learning.online.mrn); see docs/methods.md. (Called 'method' before; reward_method
    is the reward updates' learner.)"""
    rune_beta0: float = 0.05
    """RUNE: initial weight of the bonus (paper Table 4: 0.05)."""
    rune_rho: float = 1e-5
    """RUNE: the weight decays as beta0 * (1 - rho) ** step (paper Table 4: 1e-5)."""
    meta_every: int | None = None
    """MRN: environment steps between meta-steps; None: paper Table 5 for the env (walker 1000,
    quadruped 3000, door-open and sweep-into 10000, others 5000)."""
    reward_schedule: str | None = None
    """'pebble' (up to reward_epochs epochs, early stop at 0.97 training accuracy) or 'mcp'
    (ceil(reward_epochs * n / batch) steps); None: 'pebble' without mixup, 'mcp' with it (as MCP's code)."""
    reward_epochs: int = 50
    """PEBBLE's reward_update: epochs per session (see reward_schedule)."""
    reward_hidden: int = 128
    """Hidden units of a fresh ensemble (from scratch; paper 256, 4x the cost per update); a reward run
    keeps its own architecture."""
    reward_layers: int = 3
    """Hidden layers of a fresh ensemble."""
    reward_members: int = 3
    """Members of a fresh ensemble."""
    offline_labels: str = "keep"
    """With a reward run: 'keep' retrains on the run's own dataset plus the online labels at every
    session (the offline labels are most of what the reward knows); 'drop' fine-tunes it on the
    online labels only."""
    reward_min_steps: int = 50
    """Gradient steps every feedback session's reward update takes at least before the 'pebble'
    schedule may stop early (PEBBLE's 0.97-accuracy stop fires after 5-17 steps on a few hundred
    labels); 0: PEBBLE's behaviour. The 'mcp' schedule runs its full budget anyway."""
    pessimism: float = 0.0
    """k of the agent's reward, mean - k * std over the ensemble members: a penalty where the
    members disagree, far from the labelled data. 0: the ensemble mean (PEBBLE)."""
    standardize: bool = True
    """Standardise the agent's reward after every relabelling (mean 0, std 1 over the replay buffer
    and the pool), so its scale does not drift between sessions; step rewards use the same stats."""
    pool_ratio: float = 0.0
    """With a reward run: the share of every SAC batch drawn from the reward run's dataset pool,
    relabelled by the learned reward as the replay buffer is (RLPD's symmetric sampling is 0.5);
    0: the agent's own transitions only."""
    pool_queries: float = 0.0
    """With a reward run: the share of every session's queries that pair a segment of the agent's
    recent episodes with a segment of the reward run's dataset pool (known behaviour from bad to
    expert), instead of two agent segments; 0: agent against agent only (PEBBLE)."""
    init_policy: str | None = None
    """A finished `reward-eval policy` run folder (IQL on the pool, best on the same --reward-run, or a
    zero-reward behaviour-cloning start) whose agent SAC starts from (its agent.safetensors): the actor
    as IQL left it (deterministic actions equal; IQL's state-independent log-std as the log-std head's
    bias), the twin critics and their targets as IQL trained them, its network widths (the --sac preset's
    are replaced). The seed steps act with this policy instead of uniformly at random (no update during
    them), the agent's reward is standardised with the pool's statistics from the start (IQL's), and the
    critic reset after the first session is skipped (docs/pebble.md). None: SAC starts from nothing."""
    sac: str = "small"
    """SAC preset of prefdata.rl.agent (small, cpu, paper-dmc, paper-quadruped, paper-metaworld)."""
    sac_hidden: tuple[int, ...] | None = None
    """Override the preset's hidden layer widths."""
    sac_batch: int | None = None
    """Override the preset's batch size."""
    segment_length: int | None = None
    """Steps per queried segment; None: the env's (50 DMControl, 25 Meta-world)."""
    query: str = "disagreement"
    """'disagreement' (ensemble std of P(second preferred), PEBBLE/MCP), 'entropy' or 'uniform'. The first
    session from scratch is uniform whatever this says (an untrained ensemble's scores mean nothing; PEBBLE)."""
    init_factor: int = 10
    """N_init = init_factor x queries uniform candidates are scored for disagreement (paper: 10)."""
    query_window: int = 100
    """Queries are cut from the agent's last this many episodes (B-Pref's reward-model storage)."""
    reset_critic: bool = True
    """Reset the critics after the first session (PEBBLE); never with --init-policy, whose critics are
    what the offline agent learned."""
    reset_updates: int = 100
    """Extra SAC updates right after that reset (PEBBLE's reset_update)."""
    knn_k: int = 5
    """k of the k-NN state entropy (PEBBLE: 5)."""
    eval_every: int = 5000
    """Evaluate the deterministic policy every this many steps (and at the end)."""
    eval_episodes: int = 10
    """Episodes per evaluation (paper: 10)."""
    checkpoint_every: int = 10000
    """Write the resumable checkpoint at the first episode end after every this many steps."""
    seed: int = 0
    """Master seed of everything random in the run."""
    threads: int = 1
    """PyTorch intra-op threads (1 is fastest on a shared 2-core machine)."""
    pause_after: int | None = None
    """Stop with a checkpoint (as a clean kill) after this many steps in this invocation; resume to go on."""
    compile: bool = False
    """Run the agent's gradient functions as torch.compile (inductor) graphs: about 1.2x the updates a second
    at the 128 x 128 preset (docs/performance.md), after 15-60 s of compilation; the same arithmetic
    rounded differently, so not an eager run's bits (the same command still gives the same bytes on the
    same machine)."""
    command: str = ""
    """The command line, recorded in config.json."""

    def __post_init__(self) -> None:
        """Every setting checked on creation, so that a bad one is refused before any work."""
        if self.sac_hidden is not None:
            self.sac_hidden = tuple(int(h) for h in self.sac_hidden)
        self._check_numbers()
        self._check_choices()
        self._check_pool_settings()
        self._check_specs()
        self._check_agent_method()

    def _check_numbers(self) -> None:
        for name in ("queries", "interval", "steps", "reward_epochs", "reward_hidden", "reward_layers",
                     "reward_members", "init_factor", "query_window", "knn_k", "eval_every", "eval_episodes",
                     "checkpoint_every", "threads"):
            if int(getattr(self, name)) < 1:
                raise PrefDataError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("feedback", "seed_steps", "unsup_steps", "reset_updates", "seed", "reward_min_steps"):
            if int(getattr(self, name)) < 0:
                raise PrefDataError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("pause_after", "meta_every"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise PrefDataError(f"{name} must be >= 1, got {value}")
        if not (self.pessimism >= 0 and math.isfinite(self.pessimism)):
            raise PrefDataError(f"pessimism must be a finite number >= 0, got {self.pessimism}")

    def _check_choices(self) -> None:
        if self.baseline not in ("none", "sac"):
            raise PrefDataError(f"baseline must be 'none' or 'sac', got {self.baseline!r}")
        if self.baseline == "sac" and self.reward is not None:
            raise PrefDataError("--baseline sac trains on the true reward: it takes no --reward-run")
        if self.feedback == 0 and self.from_scratch:
            raise PrefDataError("feedback 0 keeps the reward as it starts: it needs a reward run (--reward-run) "
                                "to start from")
        if self.feedback == 0 and self.pool_queries > 0:
            raise PrefDataError("pool_queries is a share of the online queries, and feedback 0 asks none")
        if self.query not in QUERY_METHODS:
            raise PrefDataError(f"query must be one of {', '.join(QUERY_METHODS)}, got {self.query!r}")
        if self.offline_labels not in ("drop", "keep"):
            raise PrefDataError(f"offline_labels must be 'drop' or 'keep', got {self.offline_labels!r}")
        if self.reward_schedule not in (None, "pebble", "mcp"):
            raise PrefDataError(f"reward_schedule must be 'pebble' or 'mcp', got {self.reward_schedule!r}")

    def _check_pool_settings(self) -> None:
        """pool_ratio and pool_queries: shares, and only with a reward run (its dataset's pool)."""
        if not (0.0 <= self.pool_ratio < 1.0):
            raise PrefDataError(f"pool_ratio must lie in [0, 1), got {self.pool_ratio}")
        if self.pool_ratio > 0 and self.reward is None:
            raise PrefDataError("pool_ratio needs a reward run (--reward-run): its dataset's pool is what joins the "
                                "replay buffer")
        if not (0.0 <= self.pool_queries <= 1.0):
            raise PrefDataError(f"pool_queries must lie in [0, 1], got {self.pool_queries}")
        if self.pool_queries > 0 and self.reward is None:
            raise PrefDataError("pool_queries needs a reward run (--reward-run): its dataset's pool is what the "
                                "agent's segments are compared with")
        if self.init_policy is not None and self.reward is None:
            raise PrefDataError("init_policy needs a reward run (--reward-run): the offline agent learned on its "
                                "dataset's pool, and the online reward goes on from it")

    def _check_specs(self) -> None:
        """The env, the teacher, the mixup and the reward learner, each by its own parser."""
        from prefdata.envs import env_spec
        from reward_learning.methods import parse_method

        env_spec(self.env)
        parse_teacher(self.teacher)
        if parse_mixup(self.mixup).adapt != "none":
            raise PrefDataError("mixup: adapt=calibration follows a validation split; the online reward updates "
                                "train on every label and have none")
        if parse_method(self.reward_method).needs_validation:
            raise PrefDataError(f"reward_method {self.reward_method!r} reads a validation split; the online reward "
                                "updates train on every label and have none (forward: give eps=E)")

    def _check_agent_method(self) -> None:
        from reward_learning.online.methods import AGENT_METHODS
        from reward_learning.online.rune import RuneSchedule

        if self.agent_method not in AGENT_METHODS:
            raise PrefDataError(f"agent_method must be one of {', '.join(AGENT_METHODS)}, got {self.agent_method!r}")
        if self.agent_method != "pebble" and self.baseline == "sac":
            raise PrefDataError(f"--agent-method {self.agent_method} changes how the learned reward is used; "
                                "--baseline sac has none")
        if self.agent_method == "mrn" and self.feedback == 0:
            raise PrefDataError("--agent-method mrn steps the reward on the labels, and feedback 0 asks none")
        AGENT_METHODS[self.agent_method].check(self)
        RuneSchedule(self.rune_beta0, self.rune_rho)  # checked whichever method runs: the settings are recorded

    @property
    def from_scratch(self) -> bool:
        return self.reward is None and self.baseline == "none"

    def first_session(self) -> int:
        """The step of the first feedback session."""
        return self.seed_steps + (self.unsup_steps if self.from_scratch else self.interval)

    def labels_that_fit(self) -> int:
        """The queries the run can ask: sessions fall at ``first_session() + k * interval`` while the
        step is below ``steps``, ``queries`` each, until ``feedback`` is spent (0 for a SAC baseline)."""
        if self.baseline == "sac" or self.steps <= self.first_session():
            return 0
        sessions = -(-(self.steps - self.first_session()) // self.interval)
        return min(self.feedback, sessions * self.queries)

    def identity(self) -> dict:
        """The fields that define what is learned."""
        d = asdict(self)
        d["sac_hidden"] = None if self.sac_hidden is None else list(self.sac_hidden)
        for option in ("compile", "init_policy"):  # off, a run's identity is what it was before the option
            if not d[option]:
                d.pop(option)
        return {k: v for k, v in d.items() if k not in _MAY_CHANGE}


RENAMED = {"method": "agent_method"}
"""Fields renamed since run folders were first written, old name -> new: the identities in older
run folders' config.json and checkpoints, and the sweep cells' keys, still use the old names."""


def current_names(fields: dict) -> dict:
    """Fields an older record stored (a run folder's identity, a sweep cell's config), under today's names."""
    return {RENAMED.get(k, k): v for k, v in fields.items()}


def stored_names(fields: dict) -> dict:
    """Today's fields under the names older records stored them by: ``current_names`` undone."""
    old = {new: name for name, new in RENAMED.items()}
    return {old.get(k, k): v for k, v in fields.items()}


# Table 2 of the paper: (total feedback, queries per session, steps between sessions).
PAPER_FEEDBACK = {
    "walker": (100, 10, 20000), "cheetah": (100, 10, 20000), "quadruped": (1000, 100, 30000),
    "window-open": (400, 10, 5000), "door-unlock": (1000, 10, 5000), "button-press": (4000, 20, 5000),
    "door-open": (4000, 20, 5000), "drawer-open": (4000, 20, 5000), "sweep-into": (10000, 50, 5000),
}
PRESETS = ("cpu", "paper")
METHODS = ("pebble", "rune", "mrn")
"""The agent methods by name, the values of ``agent_method`` (reward_learning.online.methods.AGENT_METHODS,
in this order)."""


def preset(name: str, env: str) -> dict:
    """The fields a preset sets for an env: 'cpu' is the dataclass defaults; 'paper' the paper's full
    settings (1M steps, 9000 pre-training steps, Table 1 SAC, Table 2 feedback schedule)."""
    from prefdata.envs import env_spec

    if name not in PRESETS:
        raise PrefDataError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    if name == "cpu":
        return {}
    spec = env_spec(env)
    total, per_session, interval = PAPER_FEEDBACK[spec.name]
    sac = "paper-metaworld" if spec.domain == "metaworld" else (
        "paper-quadruped" if spec.name == "quadruped" else "paper-dmc")
    return {"steps": 1_000_000, "seed_steps": 1000, "unsup_steps": 9000, "feedback": total, "queries": per_session,
            "interval": interval, "sac": sac, "reward_epochs": 50, "reward_hidden": 256, "reward_layers": 3,
            "reward_members": 3, "eval_every": 10000, "eval_episodes": 10, "checkpoint_every": 50000,
            "query_window": 100, "init_factor": 10, "reset_updates": 100, "knn_k": 5}
