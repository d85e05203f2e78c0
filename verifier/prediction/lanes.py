"""Lane tables: for one reference frame, every lane chain of the map cut into 1 m slabs with each slab's
curvilinear box, queried for the box of an arc-length range of a chain in O(1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..frame import CurvilinearFrame
from ..road import RoadMap

SLAB = 1.0            # arc-length resolution of the lane tables [m]
CHAIN_LENGTH = 600.0  # the lane chains an obstacle may follow reach at least this far (or to the map's end)


class _RangeTable:
    """Sparse table for O(1) range max queries over the rows of a (n, c) array (vectorised)."""

    def __init__(self, values: np.ndarray, op, longest: int | None = None) -> None:
        """``longest``: the longest range ever queried (rows), which bounds the levels kept."""
        levels = [values]
        k = 1
        top = len(values) if longest is None else min(len(values), longest)
        while 2 * k <= top:
            prev = levels[-1]
            levels.append(op(prev[:-k], prev[k:]))
            k *= 2
        self.op = op
        n = len(values)
        self.stack = np.stack([np.concatenate([lv, np.repeat(lv[-1:], n - len(lv), axis=0)]) for lv in levels])
        self.flat = self.stack.reshape(len(levels) * n, *values.shape[1:])
        self.n = n
        # floor(log2(m)) for every possible range length m (1..n)
        self.log2 = np.zeros(n + 1, dtype=np.int64)
        self.log2[1:] = np.floor(np.log2(np.arange(1, n + 1))).astype(np.int64)

    def query(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """op over values[lo..hi] inclusive (lo <= hi)."""
        lvl = self.log2[hi - lo + 1]
        base = lvl * self.n
        # np.take: a row gather with fancy indexing is ~8x slower here (numpy 2.x)
        return self.op(np.take(self.flat, base + lo, axis=0),
                       np.take(self.flat, base + hi - np.left_shift(1, lvl) + 1, axis=0))


@dataclass(frozen=True, eq=False)
class _Chain:
    lanes: tuple[str, ...]
    offset: int          # index in the concatenated table of its first stored slab
    count: int           # number of slabs stored
    length: float
    same_dir: bool
    first: int = 0       # chain slab index of the first stored slab (slabs off the band at either end are
                         # not stored, but for one on each side: boxes there are empty anyway)


def chain_outlines(road: RoadMap, lid: str, chain_length: float, shared: dict) -> list:
    """The chains from lane ``lid`` with a box around each (its lanes' centerlines grown by their widths):
    cheap, so that only chains near a reference band get sampled (cached in ``shared``)."""
    key = ("outlines", lid, chain_length)
    hit = shared.get(key)
    if hit is None:
        hit = shared[key] = [(chain, _outline(road, chain)) for chain in road.chains_from(lid, chain_length)]
    return hit


def _outline(road: RoadMap, chain: tuple[str, ...]) -> tuple[float, float, float, float]:
    pts = np.vstack([road.lanes[lid].centerline for lid in chain])
    grow = max(road.lanes[lid].width for lid in chain) + 2.0    # a margin over the rounded corners
    lo, hi = pts.min(axis=0) - grow, pts.max(axis=0) + grow
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


class LaneTables:
    """For one reference frame: every lane chain of the map cut into 1 m slabs, each slab's curvilinear box
    (exact at the slab's corners; the rows built from it add the frame margin once, ``occupancy.boxes``)."""

    def __init__(self, road: RoadMap, ref: CurvilinearFrame, chain_length: float,
                 shared: dict | None = None) -> None:
        """``shared``: a cache of the chains' geometry, which does not depend on the reference frame (one
        per map: Verifier passes its own to every route's tables)."""
        self.road = road
        self.ref = ref
        self.chains: dict[str, list[_Chain]] = {}
        shared = {} if shared is None else shared
        boxes = []
        offset = 0
        for lid in road.lanes:
            out = []
            for chain, outline in chain_outlines(road, lid, chain_length, shared):
                if not ref.may_contain(outline):
                    continue       # wholly away from the reference band: every box would be empty
                key = ("samples", chain)
                if key not in shared:
                    shared[key] = self._chain_samples(chain, lid)
                length, n, X, Y, hd, bbox = shared[key]
                if not ref.may_contain(bbox):
                    continue
                s, d, ok = ref.to_curvilinear(X, Y)
                if not np.any(ok):
                    continue       # never within the reference band: every box would be empty (dropped)
                bad = ~ok
                s = np.where(bad, np.nan, s)
                d = np.where(bad, np.nan, d)
                # slab j spans samples j and j+1
                S = np.concatenate([s[:, :-1], s[:, 1:]], axis=0)
                D = np.concatenate([d[:, :-1], d[:, 1:]], axis=0)
                anybad = np.any(np.isnan(S), axis=0)
                S = np.where(anybad[None, :], 0.0, S)
                D = np.where(anybad[None, :], 0.0, D)
                box = np.stack([S.min(0), S.max(0), D.min(0), D.max(0)], axis=1)
                box[anybad] = [np.inf, -np.inf, np.inf, -np.inf]   # off the reference band: irrelevant
                sm = np.where(anybad, 0.0, 0.5 * (S.min(0) + S.max(0)))
                href = ref.heading_at(sm)
                align = np.cos(hd - href)
                same_dir = bool(np.all(align[~anybad] > 0.9)) if np.any(~anybad) else False
                valid = np.flatnonzero(~anybad)
                if valid.size == 0:
                    continue       # no slab within the band: every box would be empty (dropped)
                a, b = max(int(valid[0]) - 1, 0), min(int(valid[-1]) + 1, n - 1)
                boxes.append(box[a:b + 1])
                out.append(_Chain(chain, offset, b - a + 1, length, same_dir, a))
                offset += b - a + 1
            self.chains[lid] = out
        allbox = np.vstack(boxes) if boxes else np.full((1, 4), [np.inf, -np.inf, np.inf, -np.inf])
        # one sparse table over the four bounds, lower bounds negated so that one max serves all
        # a query stays within one chain: no range is longer than the longest chain's slabs
        longest = max((c.count for cs in self.chains.values() for c in cs), default=1)
        self.boxes = _RangeTable(allbox * np.array([-1.0, 1.0, -1.0, 1.0]), np.maximum, longest)
        self.d_extent = allbox[:, 2:4]
        self.slab_s_lo = allbox[:, 0]

    def _chain_samples(self, chain: tuple[str, ...], lid: str):
        """(length, slab count n, X, Y of the right edge, centre and left edge at n+1 stations, heading at
        the slab midpoints, bounding box): the chain's geometry in the map frame."""
        pts = self.road.chain_centerline(chain)
        cf = CurvilinearFrame(pts, band=max(self.road.lanes[lid].width, 4.0))
        widths = self._widths(chain, cf)
        n = max(1, int(math.ceil(cf.length / SLAB)))
        sig = np.linspace(0.0, cf.length, n + 1)
        w = np.interp(sig, widths[0], widths[1]) * 0.5
        xs, ys = [], []
        for dd in (-w, np.zeros_like(w), w):
            x, y = cf.to_cartesian(sig, dd)
            xs.append(x)
            ys.append(y)
        X, Y = np.stack(xs), np.stack(ys)
        bbox = (float(X.min()), float(Y.min()), float(X.max()), float(Y.max()))
        return cf.length, n, X, Y, cf.heading_at(0.5 * (sig[:-1] + sig[1:])), bbox

    def _widths(self, chain, cf):
        sig = [0.0]
        wid = []
        acc = 0.0
        for lid in chain:
            lane = self.road.lanes[lid]
            wid += [lane.width, lane.width]
            sig.append(acc + lane.length)
            acc += lane.length
        sx = np.repeat(np.array(sig), 2)[1:-1]
        return sx, np.array(wid)

    @staticmethod
    def slab(offset: np.ndarray, count: np.ndarray, first: np.ndarray, sig: np.ndarray) -> np.ndarray:
        """Index (in the concatenated table) of the stored slab of a chain that holds arc length sig (the
        nearest stored one beyond its stored range: off the band there, so empty)."""
        return offset + np.clip(np.floor(sig * (1.0 / SLAB)).astype(np.int64) - first, 0, count - 1)

    def query(self, offset: np.ndarray, count: np.ndarray, first: np.ndarray, sig_lo: np.ndarray,
              sig_hi: np.ndarray):
        """Curvilinear box of the union of slabs covering [sig_lo, sig_hi] of a chain (vectorised)."""
        lo = self.slab(offset, count, first, sig_lo)
        hi = self.slab(offset, count, first, sig_hi)
        np.maximum(hi, lo, out=hi)
        box = self.boxes.query(lo, hi)          # (M, 4) of (-s_lo, s_hi, -d_lo, d_hi)
        return -box[:, 0], box[:, 1], -box[:, 2], box[:, 3]
