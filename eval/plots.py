"""Figures: the reliability diagram (paper Figure 16), predicted vs true returns, and grouped bars
over seeds (paper Figure 4). Each function writes one PNG atomically and returns its path."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from prefdata.common.atomic import atomic_path  # noqa: E402


def save_figure(fig, path: str | os.PathLike, force: bool = False, dpi: int = 120, crop: bool = True) -> Path:
    """Write ``fig`` atomically as PNG and close it: cropped to its content (``bbox_inches="tight"``,
    this module's figures), or laid out with ``tight_layout`` at its own size (the reports' panels)."""
    if not crop:
        fig.tight_layout()
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight" if crop else None)
    plt.close(fig)
    return Path(path)


def reliability_diagram(rel: Mapping[str, Sequence[float]], ece: float, path: str | os.PathLike,
                        title: str = "", force: bool = False) -> Path:
    """Accuracy per confidence bin as bars, the gap to the bin's mean confidence in red, the y = x
    line; the bar shade grows with the bin's count and the fullest bin is drawn darkest.
    ``rel``: edges (B + 1,), confidence (B,), accuracy (B,), count (B,) as from ``eval.calibration``."""
    edges = np.asarray(rel["edges"], dtype=float)
    acc = np.asarray(rel["accuracy"], dtype=float)
    conf = np.asarray(rel["confidence"], dtype=float)
    count = np.asarray(rel["count"], dtype=float)
    width = np.diff(edges)
    left = edges[:-1]
    filled = count > 0
    shade = np.where(filled, 0.25 + 0.75 * count / max(count.max(), 1), 0)
    fig, (ax, axc) = plt.subplots(2, 1, figsize=(4.2, 5.2), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    fullest = int(np.argmax(count)) if filled.any() else -1
    for i in np.flatnonzero(filled):
        ax.bar(left[i], acc[i], width[i], align="edge", color="tab:blue", alpha=shade[i], edgecolor="black",
               linewidth=0.6, label="accuracy" if i == fullest else None)
        lo, hi = sorted((acc[i], conf[i]))
        ax.bar(left[i], hi - lo, width[i], bottom=lo, align="edge", color="darkred" if i == fullest else "red",
               alpha=0.9 if i == fullest else 0.35, hatch="//", edgecolor="darkred", linewidth=0.6,
               label="gap" if i == fullest else None)
    ax.plot([0.5, 1.0], [0.5, 1.0], "k--", linewidth=1, label="y = x")
    ax.set_xlim(0.5, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("accuracy")
    ax.set_title(title or "reliability", fontsize=10)
    ax.text(0.52, 0.93, f"ECE = {ece:.3f}  ({len(count)} bins)", fontsize=9,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.6"})
    ax.legend(loc="lower right", fontsize=8)
    axc.bar(left, count, width, align="edge", color="0.5", edgecolor="black", linewidth=0.5)
    axc.set_ylabel("pairs")
    axc.set_xlabel("confidence max(p, 1 - p)")
    return save_figure(fig, path, force)


def return_scatter(true_return: Sequence[float], pred_return: Sequence[float], spearman: float,
                   path: str | os.PathLike, title: str = "", force: bool = False) -> Path:
    """Predicted against true return of each held-out episode."""
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    ax.scatter(true_return, pred_return, s=12, alpha=0.7, color="tab:blue", edgecolor="none")
    ax.set_xlabel("true return")
    ax.set_ylabel("predicted return")
    ax.set_title(f"{title}  Spearman {spearman:.3f}".strip(), fontsize=10)
    ax.grid(alpha=0.3)
    return save_figure(fig, path, force)


def grouped_bars(groups: Sequence[str], methods: Sequence[str], mean: np.ndarray, low: np.ndarray,
                 high: np.ndarray, ylabel: str, path: str | os.PathLike, title: str = "",
                 force: bool = False) -> Path:
    """One cluster of bars per group, one bar per method, error bars from ``low`` to ``high``.
    mean, low, high: (G, M) with NaN where a method has no runs in a group."""
    G, M = len(groups), len(methods)
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * G * max(M, 1) + 1.5), 3.6))
    width = 0.8 / max(M, 1)
    x = np.arange(G)
    colors = plt.get_cmap("tab10")
    for m, name in enumerate(methods):
        pos = x - 0.4 + width * (m + 0.5)
        yerr = np.stack([mean[:, m] - low[:, m], high[:, m] - mean[:, m]])
        ax.bar(pos, np.nan_to_num(mean[:, m]), width, color=colors(m), label=name, edgecolor="black", linewidth=0.5)
        ok = np.isfinite(yerr).all(axis=0)
        ax.errorbar(pos[ok], mean[ok, m], yerr=yerr[:, ok], fmt="none", ecolor="black", capsize=3, linewidth=1)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xticks(x)
    ax.set_xticklabels(groups, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path, force)
