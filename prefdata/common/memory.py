"""Will a request fit in memory? Estimated from the request before anything is allocated, so that
``--n 1000000000`` is refused with a figure instead of growing until the kernel kills the process.

The estimates count the arrays a command must hold at once (float32 observations, actions and
rewards, int64 indices), times the copies its steps make; they are lower bounds of the peak, not the
peak itself, so a refusal is always right and an accepted request may still come close.
"""

from __future__ import annotations

import os

from prefdata.common.errors import PrefDataError


def available_bytes() -> int:
    """Memory this process could take now: MemAvailable of /proc/meminfo (Linux), else the free
    physical pages."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def gigabytes(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


def check_memory(needed: float, what: str, advice: str) -> None:
    """Refuse ``what`` if its estimate ``needed`` (bytes) exceeds the memory available now."""
    free = available_bytes()
    if needed > free:
        raise PrefDataError(f"{what} needs at least {gigabytes(needed)} of memory, more than the "
                            f"{gigabytes(free)} available; {advice}")


def episodes_bytes(n_episodes: int, steps: int, obs_dim: int, act_dim: int, physics_dim: int = 0) -> int:
    """Episodes as stored in memory: float32 obs, act and reward per step, float64 physics, and one
    copy while they are concatenated into one store."""
    per_step = 4 * (obs_dim + act_dim + 1) + 8 * physics_dim
    return 2 * n_episodes * steps * per_step


def pairs_bytes(n_pairs: int, segment_length: int) -> int:
    """Labelling ``n_pairs`` pairs: both segments' float64 step rewards, their int64 start and episode
    indices, and the stored row (labels, oracle labels, flag, annotator: 45 bytes)."""
    return n_pairs * (2 * segment_length * 8 + 2 * 16 + 45)
