"""Plots of a replay study: the verified share per file (and the ceiling), the verification time against
the obstacle count, the time-to-react, and the reasons cycles were not verified."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_study(report: dict, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    cycles = report["cycles"]
    paths = [_shares(report, out / "shares.png"), _times(cycles, out / "verification-time.png"),
             _ttr(cycles, out / "time-to-react.png"), _reasons(report, out / "reasons.png")]
    return paths


def _shares(report: dict, path: Path) -> Path:
    names = list(report["files"])
    ver = [100 * report["files"][n].get("verified_share", 0.0) for n in names]
    ceil = [100 * report["files"][n].get("ceiling_share", 0.0) for n in names]
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(names))
    ax.bar(x - 0.2, ver, 0.4, label="verified (with the recorded traffic)")
    ax.bar(x + 0.2, ceil, 0.4, label="verified with no obstacles (the ceiling)")
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("share of cycles [%]")
    ax.set_ylim(0, 100)
    ax.legend(loc="lower right")
    ax.set_title("verified share per recording")
    return _save(fig, path)


def _times(cycles: list[dict], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    n = np.array([c["obstacles"] for c in cycles])
    w = np.array([c["wall_ms"] for c in cycles])
    ok = np.array([c["verified"] for c in cycles], dtype=bool)
    ax.scatter(n[ok], w[ok], s=6, label="verified", alpha=0.6)
    ax.scatter(n[~ok], w[~ok], s=6, label="not verified", alpha=0.6)
    ax.set_xlabel("obstacles in the scene")
    ax.set_ylabel("verification time [ms]")
    ax.legend()
    ax.set_title("verification time against obstacle count")
    return _save(fig, path)


def _ttr(cycles: list[dict], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    t = [c["time_to_react"] for c in cycles if c["verified"]]
    ax.hist(t, bins=np.arange(0.0, 5.2, 0.2), label="verified cycles")
    ax.set_xlabel("time-to-react [s]")
    ax.set_ylabel("cycles")
    ax.legend()
    ax.set_title("time-to-react of the verified cycles")
    return _save(fig, path)


def _reasons(report: dict, path: Path) -> Path:
    reasons = list(report["overall"].get("reasons", {}).items())[:10]
    fig, ax = plt.subplots(figsize=(9, 4))
    labels = [k[:70] for k, _ in reasons][::-1]
    ax.barh(np.arange(len(reasons)), [n for _, n in reasons][::-1], label="cycles")
    ax.set_yticks(np.arange(len(reasons)), labels, fontsize=7)
    ax.set_xlabel("cycles not verified")
    ax.legend(loc="lower right")
    ax.set_title("why cycles were not verified")
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
