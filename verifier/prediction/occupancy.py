"""The prediction's result: the occupancy of every obstacle as boxes in the curvilinear frame per time
interval, with named columns (``OccupancySet``), and the parts it is assembled from (``Rows``)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np


@dataclass(frozen=True, eq=False)
class Columns:
    """The per-box columns of the occupancy (their meaning: ``OccupancySet``)."""

    step: np.ndarray
    obs: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    d_lo: np.ndarray
    d_hi: np.ndarray
    s_stop: np.ndarray
    a_brake: np.ndarray
    follow: np.ndarray
    cut_in: np.ndarray
    v_hi: np.ndarray


@dataclass(frozen=True, eq=False)
class OccupancySet(Columns):
    """Boxes [s_lo, s_hi] x [d_lo, d_hi] per time interval k, sorted by k (``offsets`` is CSR).

    ``s_stop``: a lower bound on s_b + v_b^2 / (2 |a_b|) of the obstacle (its earliest possible stop),
    used by the safe-distance terminal constraint (eq. 4, 26). ``same_dir``: the box comes from a lane
    running along the reference path. ``follow``: the row comes from lane-following along the reference
    direction, so its obstacle can be a legal follower (Sec. V-C: rear traffic keeps its distance); never a
    cut-in row.
    ``cut_in``: the row is a vehicle's possible position in one of the ego's lanes that it can only reach by
    changing into that lane ahead of the ego (a vehicle from another lane, or one behind the ego in its
    lane overtaking and coming back): legal only where rule 2 of the assumptions allows (verifier.cut_in).
    ``v_hi``: an upper bound on the obstacle's speed at the end of the row's interval (inf: none known).
    """

    t0: float
    dt: float
    steps: int
    offsets: np.ndarray
    obstacle_ids: tuple[int, ...]

    def __len__(self) -> int:
        return int(self.step.shape[0])

    def interval(self, k0: int, k1: int) -> slice:
        """Rows of time intervals k0 <= k < k1."""
        k0 = max(0, min(k0, self.steps))
        k1 = max(0, min(k1, self.steps))
        return slice(int(self.offsets[k0]), int(self.offsets[k1]))

    def at(self, k: int) -> np.ndarray:
        """Boxes of interval k as rows (s_lo, s_hi, d_lo, d_hi)."""
        sl = self.interval(k, k + 1)
        return np.stack([self.s_lo[sl], self.s_hi[sl], self.d_lo[sl], self.d_hi[sl]], axis=1)

    def enlarged(self, radius: float) -> np.ndarray:
        """All boxes grown by ``radius`` (Minkowski sum with a disc is inside the grown box; Sec. IV)."""
        return np.stack([self.s_lo - radius, self.s_hi + radius, self.d_lo - radius, self.d_hi + radius], axis=1)


@dataclass(frozen=True, eq=False)
class Rows(Columns):
    """A part of an OccupancySet before it is assembled: one entry per box, the OccupancySet's columns by
    name (see there); ``keep``: the entries to keep (None: every one)."""

    keep: np.ndarray | None = None

    def masked(self, mask: np.ndarray) -> Rows:
        """These rows, keeping only those also in ``mask``."""
        return replace(self, keep=mask if self.keep is None else mask & self.keep)


def boxes(step: np.ndarray, obs: np.ndarray, s_lo: np.ndarray, s_hi: np.ndarray, d_lo: np.ndarray,
          d_hi: np.ndarray, margin: tuple[float, float], a_brake) -> Rows:
    """Rows from box columns, grown by ``margin`` = (along s, along d) and masked to the non-empty boxes."""
    ms, md = margin
    keep = (s_lo <= s_hi) & (d_lo <= d_hi) & np.isfinite(s_lo) & np.isfinite(d_lo)
    n = step.shape[0]
    return Rows(step=step, obs=obs, s_lo=s_lo - ms, s_hi=s_hi + ms, d_lo=d_lo - md, d_hi=d_hi + md, s_stop=s_lo - ms,
                a_brake=np.broadcast_to(a_brake, (n,)), follow=np.zeros(n, dtype=bool), cut_in=np.zeros(n, dtype=bool),
                v_hi=np.full(n, np.inf), keep=keep)


COLUMNS = tuple(f.name for f in fields(Columns))
_EMPTY = {"step": np.int64, "obs": np.int64, "follow": bool, "cut_in": bool}


def assemble(parts: list[Rows], t0: float, dt: float, steps: int, ids: tuple[int, ...]) -> OccupancySet:
    """The OccupancySet of the parts' rows (those each part keeps), sorted by interval."""
    if parts:
        cols = [np.concatenate([getattr(p, c) for p in parts]) if len(parts) > 1 else getattr(parts[0], c)
                for c in COLUMNS]
        if all(p.keep is None for p in parts):
            rows = None
        else:
            rows = np.flatnonzero(np.concatenate([np.ones(len(p.step), dtype=bool) if p.keep is None else p.keep
                                                  for p in parts]))
    else:
        cols = [np.zeros(0, dtype=_EMPTY.get(c, float)) for c in COLUMNS]
        rows = None
    # a stable sort by interval; on 16-bit keys numpy uses a radix sort (steps < 32768 always here)
    step = cols[0] if rows is None else np.take(cols[0], rows)
    key = step.astype(np.int16) if steps < 2 ** 15 else step
    order = np.argsort(key, kind="stable")
    if rows is not None:
        order = np.take(rows, order)
    c = dict(zip(COLUMNS, (np.take(col, order) for col in cols)))
    offsets = np.searchsorted(c["step"], np.arange(steps + 1), side="left")
    return OccupancySet(t0=t0, dt=dt, steps=steps, step=c["step"].astype(np.int64), obs=c["obs"].astype(np.int64),
                        s_lo=c["s_lo"], s_hi=c["s_hi"], d_lo=c["d_lo"], d_hi=c["d_hi"], s_stop=c["s_stop"],
                        a_brake=c["a_brake"], follow=c["follow"].astype(bool), cut_in=c["cut_in"].astype(bool),
                        v_hi=c["v_hi"], offsets=offsets, obstacle_ids=ids)
