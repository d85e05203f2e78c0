"""Per-run plots (PNG): x-y view with lanes, obstacles and the intended / verified / executed motion,
and s-t / v-t / a-t profiles with the gateway's mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _occupancy_to_show(tr):
    """The occupancy at the time-to-react of the verified trajectory in execution when the first fail-safe
    command was sent (or of the last adopted one if there was none)."""
    occ = tr.get("occupancy") or []
    if not occ:
        return None
    modes = np.array(tr["mode"])
    first_fs = np.nonzero(modes == 2)[0]
    if first_fs.size:
        t_fs = tr["t"][first_fs[0]]
        before = [o for o in occ if o[0] <= t_fs]
        if before:
            return before[-1]
    return occ[-1]


def plot_run(result, road, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon as MPoly

    from .judge import box

    tr = result.trace
    fig = plt.figure(figsize=(12, 7))
    ax = fig.add_subplot(2, 1, 1)
    for lane in road.lanes.values():
        f = lane.frame
        s = np.linspace(0, f.length, 200)
        for d, style in ((0.0, ":"), (0.5 * lane.width, "-"), (-0.5 * lane.width, "-")):
            x, y = f.to_cartesian(s, np.full_like(s, d))
            ax.plot(x, y, style, color="0.75" if lane.kind == "driving" else "0.85", lw=0.8)
    x, y = np.array(tr["x"]), np.array(tr["y"])
    for _, ix, iy in tr["intended"][::5]:
        ax.plot(ix, iy, color="tab:blue", alpha=0.25, lw=0.8)
    for _, vx, vy, k in tr["verified"][::5]:
        ax.plot(vx[:k + 1], vy[:k + 1], color="tab:green", alpha=0.35, lw=1)
        ax.plot(vx[k:], vy[k:], color="tab:red", alpha=0.35, lw=1)
    ax.plot(x, y, color="k", lw=2, label="executed")
    occ = _occupancy_to_show(tr)
    if occ is not None:
        t_occ, polys = occ
        for pts in polys:
            ax.add_patch(MPoly(pts, closed=True, fc="tab:purple", ec="tab:purple", alpha=0.15))
        ax.plot([], [], color="tab:purple", alpha=0.4, lw=6, label=f"occupancy at t_TTR (verified at {t_occ:.1f} s)")
    if tr["agents"]:
        for i in range(0, len(tr["agents"]), max(1, len(tr["agents"]) // 6)):
            for (ax_, ay_, ayaw, L, W) in tr["agents"][i]:
                ax.add_patch(MPoly(np.array(box(ax_, ay_, ayaw, L, W).exterior.coords), fill=False,
                                   ec="tab:orange", alpha=0.3 + 0.7 * i / len(tr["agents"])))
    ax.plot([], [], color="tab:blue", label="intended")
    ax.plot([], [], color="tab:green", label="verified (intended part)")
    ax.plot([], [], color="tab:red", label="fail-safe part")
    pad = 25
    ax.set_xlim(x.min() - pad, x.max() + pad)
    ax.set_ylim(y.min() - pad / 2, y.max() + pad / 2)
    ax.set_aspect("equal", adjustable="box")
    ax.legend(loc="upper left", fontsize=8)
    status = "COLLISION" if result.collision else "no collision"
    ax.set_title(f"{result.name}: {status}, interventions {result.interventions}, "
                 f"min distance {result.min_distance:.2f} m")
    t = np.array(tr["t"])
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    for j, (vals, lab) in enumerate(((s, "s [m]"), (tr["v"], "v [m/s]"), (tr["a"], "a [m/s^2]"))):
        a2 = fig.add_subplot(2, 3, 4 + j)
        a2.plot(t, vals, color="k")
        mode = np.array(tr["mode"])
        for m, col in ((2, "tab:red"), (0, "0.8")):
            mask = mode == m
            if np.any(mask):
                a2.fill_between(t, np.min(vals), np.max(vals), where=mask, color=col, alpha=0.2, lw=0)
        a2.set_xlabel("t [s]")
        a2.set_ylabel(lab)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
