"""Per-run plots (PNG): x-y view with lanes, obstacles and the intended / verified / executed motion,
and s-t / v-t / a-t profiles with the gateway's mode. Every panel has axis labels with units, and every
legend entry names something drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np

MODE_BANDS = ((2, "tab:red", "FAILSAFE commanded"), (0, "0.6", "STANDSTILL commanded"))
STRETCH_ABOVE = 10.0    # x-y extent ratio beyond which the view is stretched across (long straight roads)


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


def _lanes(ax, road) -> None:
    for lane in road.lanes.values():
        f = lane.frame
        s = np.linspace(0, f.length, 200)
        for d, style in ((0.0, ":"), (0.5 * lane.width, "-"), (-0.5 * lane.width, "-")):
            x, y = f.to_cartesian(s, np.full_like(s, d))
            ax.plot(x, y, style, color="0.75" if lane.kind == "driving" else "0.85", lw=0.8)


def _trajectories(ax, tr) -> None:
    """Every fifth intended and verified trajectory; a legend entry only for a kind that was drawn."""
    intended = tr["intended"][::5]
    for i, (_, ix, iy) in enumerate(intended):
        ax.plot(ix, iy, color="tab:blue", alpha=0.25, lw=0.8, label="intended (every 5th)" if i == 0 else None)
    verified = tr["verified"][::5]
    for i, (_, vx, vy, k) in enumerate(verified):
        ax.plot(vx[:k + 1], vy[:k + 1], color="tab:green", alpha=0.35, lw=1,
                label="verified, intended part" if i == 0 else None)
        ax.plot(vx[k:], vy[k:], color="tab:red", alpha=0.35, lw=1, label="verified, fail-safe part" if i == 0 else None)


def _occupancy(ax, tr) -> None:
    from matplotlib.patches import Polygon as MPoly

    occ = _occupancy_to_show(tr)
    if occ is None or not occ[1]:
        return
    t_occ, polys = occ
    for i, pts in enumerate(polys):
        ax.add_patch(MPoly(pts, closed=True, fc="tab:purple", ec="tab:purple", alpha=0.15,
                           label=f"occupancy at t_TTR (verified at {t_occ:.1f} s)" if i == 0 else None))


def _agents(ax, tr) -> None:
    """The other road users' boxes at six times, darker later."""
    from matplotlib.patches import Polygon as MPoly

    from .judge import box

    agents = tr["agents"]
    first = True
    for i in range(0, len(agents), max(1, len(agents) // 6)):
        for (ax_, ay_, ayaw, L, W) in agents[i]:
            ax.add_patch(MPoly(np.array(box(ax_, ay_, ayaw, L, W).exterior.coords), fill=False, ec="tab:orange",
                               alpha=0.3 + 0.7 * i / len(agents),
                               label="other road users (6 times, darker later)" if first else None))
            first = False


def fit_view(ax, x: np.ndarray, y: np.ndarray) -> str:
    """Fit the x-y view to the executed motion: to scale, unless that makes the road a hairline (a long
    straight run), then with the lanes kept apart and not to scale (said in the returned title note)."""
    pad = 25
    ax.set_xlim(x.min() - pad, x.max() + pad)
    ax.set_ylim(y.min() - pad / 2, y.max() + pad / 2)
    if (x.max() - x.min() + 2 * pad) / (y.max() - y.min() + pad) <= STRETCH_ABOVE:
        ax.set_aspect("equal", adjustable="box")
        return ""
    return " (not to scale: y stretched)"


def _xy(ax, result, road) -> None:
    tr = result.trace
    _lanes(ax, road)
    x, y = np.array(tr["x"]), np.array(tr["y"])
    _trajectories(ax, tr)
    _occupancy(ax, tr)
    _agents(ax, tr)
    ax.plot(x, y, color="k", lw=2, label="executed (ego rear axle)")
    note = fit_view(ax, x, y)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize=8)
    status = "COLLISION" if result.collision else "no collision"
    ax.set_title(f"{result.name}: {status}, interventions {result.interventions}, "
                 f"min distance {result.min_distance:.2f} m{note}")


def _profile(ax, t: np.ndarray, vals: np.ndarray, label: str, mode: np.ndarray) -> None:
    """One signal over time with the commanded mode's bands (a legend entry only for a band drawn)."""
    ax.plot(t, vals, color="k", label="executed")
    for m, col, name in MODE_BANDS:
        mask = mode == m
        if np.any(mask):
            ax.fill_between(t, np.min(vals), np.max(vals), where=mask, color=col, alpha=0.2, lw=0, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(label)
    ax.legend(loc="best", fontsize=7)


def plot_run(result, road, path: Path) -> Path:
    """The run's figure written to ``path`` (PNG)."""
    import matplotlib.pyplot as plt

    fig = run_figure(result, road)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run_figure(result, road):
    """The x-y view above the s-t, v-t and a-t profiles of a run recorded with ``record=True``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = result.trace
    fig = plt.figure(figsize=(12, 7))
    _xy(fig.add_subplot(2, 1, 1), result, road)
    t, x, y = np.array(tr["t"]), np.array(tr["x"]), np.array(tr["y"])
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    mode = np.array(tr["mode"])
    for j, (vals, lab) in enumerate(((s, "distance travelled s [m]"), (np.array(tr["v"]), "speed v [m/s]"),
                                     (np.array(tr["a"]), "acceleration a [m/s^2]"))):
        _profile(fig.add_subplot(2, 3, 4 + j), t, vals, lab, mode)
    fig.tight_layout()
    return fig
