"""Plots of a replay study: the verified share per file (and the ceiling), the verification's CPU time
against the obstacle count, the time-to-react, and the reasons cycles were not verified. Every panel has
its axes labelled with units and a legend of what it draws, and only that."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402


def plot_study(report: dict, out: Path) -> list[Path]:
    """The study's figures as PNG files in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in study_figures(report).items():
        paths.append(_save(fig, out / f"{name}.png"))
    return paths


def study_figures(report: dict) -> dict[str, Figure]:
    cycles = report["cycles"]
    return {"shares": _shares(report), "verification-time": _times(cycles), "time-to-react": _ttr(cycles),
            "reasons": _reasons(report)}


def _shares(report: dict) -> Figure:
    names = list(report["files"])
    ver = [100 * report["files"][n].get("verified_share", 0.0) for n in names]
    ceil = [100 * report["files"][n].get("ceiling_share", 0.0) for n in names]
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(names))
    ax.bar(x - 0.2, ver, 0.4, label="verified (with the recorded traffic)")
    ax.bar(x + 0.2, ceil, 0.4, label="verified with no obstacles (the ceiling)")
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_xlabel("recording")
    ax.set_ylabel("share of cycles [%]")
    ax.set_ylim(0, 100)
    ax.legend(loc="lower right")
    ax.set_title("verified share per recording")
    return fig


def _times(cycles: list[dict]) -> Figure:
    fig, ax = plt.subplots(figsize=(6, 4))
    n = np.array([c["obstacles"] for c in cycles])
    cpu = np.array([c["cpu_ms"] for c in cycles])
    ok = np.array([c["verified"] for c in cycles], dtype=bool)
    for sel, label in ((ok, "verified"), (~ok, "not verified")):
        if sel.any():
            ax.scatter(n[sel], cpu[sel], s=6, label=label, alpha=0.6)
    ax.set_xlabel("obstacles in the scene [count]")
    ax.set_ylabel("verification CPU time [ms]")
    _legend(ax)
    ax.set_title("verification CPU time against obstacle count")
    return fig


def _ttr(cycles: list[dict]) -> Figure:
    fig, ax = plt.subplots(figsize=(6, 4))
    t = [c["time_to_react"] for c in cycles if c["verified"]]
    if t:
        ax.hist(t, bins=np.arange(0.0, 5.2, 0.2), label="verified cycles")
    ax.set_xlabel("time-to-react [s]")
    ax.set_ylabel("cycles [count]")
    _legend(ax)
    ax.set_title("time-to-react of the verified cycles")
    return fig


def _reasons(report: dict) -> Figure:
    reasons = list(report["overall"].get("reasons", {}).items())[:10]
    fig, ax = plt.subplots(figsize=(9, 4))
    if reasons:
        labels = [k[:70] for k, _ in reasons][::-1]
        ax.barh(np.arange(len(reasons)), [n for _, n in reasons][::-1], label="cycles not verified")
        ax.set_yticks(np.arange(len(reasons)), labels, fontsize=7)
    ax.set_xlabel("cycles not verified [count]")
    ax.set_ylabel("reason (the ten most frequent)")
    _legend(ax, loc="lower right")
    ax.set_title("why cycles were not verified")
    return fig


def _legend(ax, **kw) -> None:
    """A legend of what the axes draw; a note instead when they draw nothing."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)
    else:
        ax.text(0.5, 0.5, "no cycles to show", transform=ax.transAxes, ha="center", va="center")


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
