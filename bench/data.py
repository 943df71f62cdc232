"""The datasets of a sweep, made once each and kept under the cache folder by content key.

A pool recipe is generated once with oracle labels (``pool-KEY.h5``); every teacher's dataset is a
relabelling of it (``NAME-TEACHER-KEY.h5``), so cells that differ only in the teacher see the same
segments. Files are written under a temporary name and renamed, so two workers that build the same
file at once (a cluster without a shared folder, say) both leave a complete, identical file.
"""

from __future__ import annotations

from pathlib import Path

from bench.grid import DatasetSpec, PoolRecipe, safe_name
from prefdata.common.atomic import atomic_path
from prefdata.teachers import Annotator, parse_teacher


def pool_path(cache: Path, pool: PoolRecipe) -> Path:
    return cache / f"pool-{safe_name(pool.env)}-{pool.key[:16]}.h5"


def dataset_path(cache: Path, spec: DatasetSpec) -> Path:
    """Where ``spec``'s file lives: the file itself for a path dataset without a teacher."""
    if spec.pool is None and spec.teacher is None:
        assert spec.path is not None  # a spec names a pool or a path (grid.DatasetSpec)
        return Path(spec.path)
    return cache / f"{safe_name(spec.name)}-{safe_name(str(spec.teacher))}-{spec.key[:16]}.h5"


def _build(target: Path, write) -> Path:
    """Run ``write(tmp_path)`` and rename the result onto ``target``, unless it already exists."""
    if target.exists():
        return target
    with atomic_path(target, force=True) as tmp:
        tmp.unlink()  # the writers refuse to overwrite; they get the fresh name in the same folder
        write(tmp)
    return target


def ensure_pool(cache: Path, pool: PoolRecipe) -> Path:
    from prefdata.generate import GenerateConfig, generate
    from prefdata.sources import resolve

    def write(tmp: Path) -> None:
        config = GenerateConfig(n_pairs=pool.n, annotators=[Annotator("oracle", parse_teacher("oracle"))],
                                segment_length=pool.segment_length, n_pool_episodes=pool.episodes,
                                n_heldout=pool.heldout, seed=pool.seed,
                                command=f"reward-sweep pool recipe {pool.to_dict()}")
        generate(resolve(pool.env, **dict(pool.env_options)), config, tmp)

    return _build(pool_path(cache, pool), write)


def ensure_dataset(cache: Path, spec: DatasetSpec) -> Path:
    """The dataset file of ``spec``, built (pool, then relabelling) if it is not there yet."""
    from prefdata.relabel import relabel

    target = dataset_path(cache, spec)
    if target.exists() or (spec.pool is None and spec.teacher is None):
        return target
    base = ensure_pool(cache, spec.pool) if spec.pool is not None else Path(str(spec.path))
    params = parse_teacher(str(spec.teacher))

    def write(tmp: Path) -> None:
        relabel(base, tmp, [Annotator(params.name, params)], seed=spec.seed,
                command=f"reward-sweep dataset {spec.name} teacher {spec.teacher} seed {spec.seed}")

    return _build(target, write)
