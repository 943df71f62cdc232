"""A sweep cell that runs PEBBLE online (``pebble-finetune``): from scratch, or fine-tuning from a
reward trained offline on the cell's dataset, so that the online benchmarks (docs/pebble.md) are
grids run by ``reward-sweep``, resumable, one cell per seed and setting.

A ``learner`` axis names the reward learner as the robustness grids do (``pebble``, ``mcp``,
``rime``, ``pebble+beta=8``, ...) or ``sac`` for SAC on the true reward. A grid with
``cell = "bench.cells.online"`` sets ``pebble-finetune``'s settings (fields of
``reward_learning.online.config.FinetuneConfig``: steps, feedback, queries, mixup, reward_method, pessimism,
pool_ratio, pool_queries, baseline, agent_method, ...) in ``[train]`` or as ``[grid]`` axes; the online teacher is
``online_teacher`` (the grid's ``teacher`` axis labels the cell's dataset, as everywhere). With an
``[offline]`` table (fields of ``reward_learning.TrainConfig``) the cell first trains that reward on
its dataset and fine-tunes from it; without one the run starts from scratch and the dataset only
names the task (its env). ``baseline = "sac"``: SAC on the true reward, the upper line. With a
``[policy]`` table as well (``reward-eval policy``'s settings, as a robustness grid's, plus ``reward =
"learned"`` (default) or ``"zero"``), the cell next trains IQL on its dataset's pool relabelled by that
reward (or a zero reward: a behaviour-cloning start) and fine-tunes from that agent
(``pebble-finetune --init-policy``, docs/pebble.md).

Returned metrics: ``final_return``, ``best_return``, ``final_success`` (Meta-world), the last
evaluation's ``reward_spearman`` and ``ensemble_std``, ``queries``, ``labels``, ``pool_labels``,
``offline_labels``, ``wall_s``, with ``[policy]`` the IQL run's ``initial_return`` and
``initial_score``, and ``return_at_NNNNNNN``: the true evaluation return at every evaluation step, for the
learning curves.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from prefdata.common.errors import PrefDataError

_SET_BY_CELL = ("env", "reward", "teacher", "command", "threads")
"""FinetuneConfig fields the cell sets itself: the env from the dataset, the reward from the
[offline] table, the teacher from online_teacher, one thread per cell."""


_OPTIONAL = ("compile", "init_policy")
"""Online settings a cell's config holds only when set, so that older cells keep their keys."""


def resolve(params: dict) -> dict:
    """``{"online": FinetuneConfig fields, "offline": TrainConfig fields or None}``, defaults filled in.

    The online fields keep the names they had when the committed cells were keyed
    (``reward_learning.online.config.stored_names``: ``agent_method`` is stored as ``method``), since
    a cell's key is a hash of this config and renaming a field must rerun no finished cell; ``run``
    maps them back. A grid gives the new name (the old one is refused with it)."""
    from bench.cells.default import _build
    from bench.cells.robustness import split_learner
    from reward_learning.online.config import RENAMED, stored_names
    from reward_learning.online.finetune import FinetuneConfig
    from reward_learning.trainer import TrainConfig

    params = dict(params)
    offline = params.pop("offline", None)
    teacher = params.pop("online_teacher", "mistake")
    learner = params.pop("learner", None)
    if learner is not None:  # as the robustness grids name learners; 'sac': the true-reward line
        taken = sorted({"baseline", "reward_method", "mixup"} & set(params))
        if taken:
            raise PrefDataError(f"grid: a learner axis sets {', '.join(taken)}; give one or the other")
        if learner == "sac":
            params["baseline"] = "sac"
        else:
            params["reward_method"], params["mixup"] = split_learner(learner)
    if "eval" in params:
        raise PrefDataError("grid: the online cell has no [eval] table")
    start = params.pop("policy", None)
    for old_name, name in RENAMED.items():
        if old_name in params:
            raise PrefDataError(f"grid: the online cell's {old_name!r} is now {name!r} (reward_method is the reward "
                                "updates' learner)")
    clash = sorted(set(params) & set(_SET_BY_CELL))
    if clash:
        raise PrefDataError(f"grid: {', '.join(clash)} is set by the online cell (the env comes from the dataset, "
                            "the reward from [offline], the teacher from online_teacher)")
    # the env and the reward are placeholders here: the dataset and the offline run give them in run()
    probe = _build(FinetuneConfig, {**params, "env": "walker", "teacher": teacher, "threads": 1,
                                    "reward": "offline-run" if offline is not None else None},
                   "[train]/[grid]")
    online = stored_names({k: v for k, v in dataclasses.asdict(probe).items() if k not in ("env", "reward", "command")})
    online = {k: v for k, v in online.items() if k not in _OPTIONAL or v}  # off: the key it had before the option
    if offline is not None:
        if not isinstance(offline, dict):
            raise PrefDataError("grid: [offline] must be a table of reward-train settings")
        seed = online["seed"]
        offline = dataclasses.asdict(_build(TrainConfig, {"seed": seed, **offline, "threads": 1,
                                                          "command": "reward-sweep"}, "[offline]"))
    config = {"online": online, "offline": offline}
    if start is not None:  # only then in the config: older cells keep their keys
        config["policy"] = _start_settings(start, offline)
    return config


def _start_settings(table: object, offline: dict | None) -> dict:
    """The [policy] table of an online grid: the IQL start's settings, checked."""
    from eval.policy import policy_settings

    if not isinstance(table, dict):
        raise PrefDataError("grid: [policy] must be a table of reward-eval policy settings")
    if offline is None:
        raise PrefDataError("grid: the online cell's [policy] trains IQL on the [offline] reward's dataset; give "
                            "an [offline] table")
    table = dict(table)
    reward = table.pop("reward", "learned")
    if reward not in ("learned", "zero"):
        raise PrefDataError(f"grid: [policy] reward must be 'learned' or 'zero' (a behaviour-cloning start), got "
                            f"{reward!r}")
    if table.get("reward_scale", "standardise") != "standardise":
        raise PrefDataError("grid: [policy] reward_scale must be 'standardise' in an online grid: fine-tuning "
                            "standardises the reward, and IQL's critics must be in the same units")
    return {**policy_settings(table), "reward": reward}


def start_folder(dataset: Path, config: dict, workdir: Path, shared: Path | None) -> Path:
    """Where a cell's offline reward (``reward/``) and IQL start (``iql/``) are trained.

    With a sweep's ``shared`` folder: ``shared/start-KEY``, KEY the sha256 of the dataset file's bytes,
    the ``[offline]`` and ``[policy]`` settings and the seed, so the cells that differ only in their
    online settings (pool_ratio, the reward updates, ...) train their start once: it is the same run
    either way, since every random stream of it is seeded from those settings. A cell that began
    before starts were shared (``work/reward`` exists), or one run outside a sweep, keeps ``workdir``.
    The code's version is not in KEY, as it is not in a cell's: a sweep resumed after a change to the
    reward or IQL code reuses the starts it has. The runs record their paths as the sweep gave them
    (relative to where it ran, for a relative ``--out``), so resume a sweep from the same folder."""
    from bench.grid import content_key
    from prefdata.format.read import file_hash

    if shared is None or config["offline"] is None or (workdir / "reward").exists():
        return workdir
    key = content_key({"dataset": file_hash(dataset), "offline": config["offline"], "policy": config.get("policy"),
                       "seed": config["online"]["seed"]})
    return shared / f"start-{key[:16]}"


@contextlib.contextmanager
def _held(folder: Path, workdir: Path) -> Iterator[None]:
    """An exclusive lock on a shared start while it is trained or read (the cells of other workers wait;
    the lock goes with the process that holds it, so a killed cell leaves a start the next one resumes)."""
    if folder == workdir:
        yield
        return
    import fcntl

    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f"{folder.name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def run(dataset: Path, config: dict, workdir: Path, shared: Path | None = None) -> dict:
    """Train the offline reward (resuming), run or resume the online run, return the metrics.

    ``shared`` (the sweep's ``OUT/shared``): train the reward and the IQL start there, once for every
    cell with the same dataset, offline and policy settings and seed (``start_folder``); the metrics
    are the same as from a cell that trains its own."""
    from prefdata.common.runfolder import INCOMPLETE, read_json, write_json
    from prefdata.format import PreferenceDataset
    from reward_learning.online.config import current_names
    from reward_learning.online.finetune import FinetuneConfig, finetune
    from reward_learning.trainer import TrainConfig, train

    with PreferenceDataset(dataset) as ds:
        env = str(ds.attrs.get("env"))
    online = current_names(config["online"])
    if online.get("sac_hidden") is not None:
        online["sac_hidden"] = tuple(online["sac_hidden"])
    reward = None
    start: dict = {}
    folder = start_folder(dataset, config, workdir, shared)
    with _held(folder, workdir):
        if config["offline"] is not None:
            reward = str(train(dataset, TrainConfig(**config["offline"]), folder / "reward", resume=True))
        if config.get("policy") is not None:
            from eval.policy import PolicyCheck, PolicyCheckConfig, run_policy_check

            settings = dict(config["policy"])
            iql_reward = settings.pop("reward")
            kw: dict[str, Any] = {k: (tuple(v) if k == "hidden" else v) for k, v in settings.items()}
            iql_out = folder / "iql"
            done = PolicyCheck.folder_at(iql_out)
            if folder != workdir and done.finished() and not (iql_out / INCOMPLETE).exists():
                iql = read_json(iql_out / done.summary)  # another cell's, finished: read, never reopened
            else:
                iql = run_policy_check(PolicyCheckConfig(dataset=str(dataset),
                                                         run=reward if iql_reward == "learned" else None,
                                                         reward=iql_reward, out=str(iql_out), seed=online["seed"],
                                                         **kw),
                                       resume=iql_out.exists())
            online["init_policy"] = str(iql_out)
            start = {"initial_return": float(iql["final_return"]), "initial_score": float(iql["final_score"])}
    if folder != workdir:  # where this cell's start is, for a reader of the cell's folder
        write_json(workdir / "start.json", {"start": str(folder), "reward": reward,
                                            "init_policy": online.get("init_policy")}, indent=1)
    fc = FinetuneConfig(**online, env=env, reward=reward, command="reward-sweep (bench.cells.online)")
    out = workdir / "online"
    summary = finetune(fc, out, resume=(out / "config.json").exists())
    import csv

    with open(out / "curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1] if rows else {}

    def num(row: dict, key: str) -> float:
        try:
            return float(row.get(key, "nan"))
        except ValueError:
            return math.nan

    metrics = {"final_return": float(summary["final_eval_return"]), "best_return": float(summary["best_eval_return"]),
               "final_success": float(summary["final_eval_success"]), "reward_spearman": num(last, "reward_spearman"),
               "ensemble_std": num(last, "ensemble_std"), "queries": float(summary["queries"]),
               "labels": float(summary["labels"]), "pool_labels": float(summary.get("pool_labels", 0)),
               "offline_labels": float(summary.get("offline_labels", 0)), "wall_s": float(summary["wall_s"]), **start}
    for row in rows:
        metrics[f"return_at_{int(float(row['step'])):07d}"] = num(row, "eval_return")
        metrics[f"queries_at_{int(float(row['step'])):07d}"] = num(row, "queries")  # online labels asked by then
    return metrics
