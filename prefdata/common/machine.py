"""The machine a figure came from: the CPU's model name and its widest vector extension, for logs,
cards, benchmarks and every sweep cell's record (results from two CPUs differ in their last bits, and
their timings are not comparable)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_name(cpuinfo: str | None = None) -> str:
    """``"<model name> (<AVX-512|AVX2|no AVX2>, <n> logical cores)"`` from /proc/cpuinfo (or the text
    given); where there is none, what ``platform`` knows."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return platform.processor() or platform.machine() or "unknown CPU"
    lines = cpuinfo.splitlines()
    name = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "unknown CPU")
    flags = set().union(*(ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags")))
    isa = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return f"{name} ({isa}, {os.cpu_count()} logical cores)"


def machine_kind() -> str:
    """What decides a generated dataset's last bits: the CPU's vector extension and the BLAS kernel
    numpy uses (the rollouts' policy products go through it), e.g. ``AMD EPYC (AVX2) / openblas:Haswell``."""
    import numpy

    try:
        from threadpoolctl import threadpool_info
    except ImportError:  # not a dependency of the toolkit itself: numpy's own build record then
        try:
            blas = str(numpy.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"])
        except Exception:  # the layout of numpy's record differs between releases
            blas = "unknown blas"
    else:
        # numpy's own BLAS only: the libraries loaded later (torch's, scipy's, OpenMP) do not decide the rollouts,
        # and counting them would make the kind depend on what the process imported first
        ours = [d for d in threadpool_info() if d.get("user_api") == "blas" and "numpy" in str(d.get("filepath", ""))]
        blas = ",".join(f"{d.get('internal_api')}:{d.get('architecture')}" for d in ours) or "no blas"
    return f"{cpu_name().split(',')[0]}) / {blas}"

