"""Curvilinear frame along a reference path Γ: (x, y) <-> (s, d), heading and curvature at s (Sec. II).

The path is a polyline. Normals are interpolated linearly along each segment between the vertex
normals (bisectors), so the map (s, d) -> (x, y) and its inverse are exactly continuous across segment
joints, and the round trip is exact inside the validity band |d| < ``band``. Points outside the band
(where the interpolated normals could cross) or beyond the ends are reported invalid, never given a
wrong (s, d).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from .errors import FrameError

_CELL = 1.0        # spatial hash cell [m]
_WINDOW = 2        # segments checked on each side of the hashed guess
_OFFSETS = np.arange(-_WINDOW, _WINDOW + 1)


class CurvilinearFrame:
    """A reference path with the curvilinear coordinates of Fig. 5."""

    def __init__(self, points: np.ndarray, band: float = 25.0, max_spacing: float = 1.0) -> None:
        raw = np.asarray(points, dtype=float)
        if raw.ndim != 2 or raw.shape[0] < 2 or raw.shape[1] != 2 or not np.all(np.isfinite(raw)):
            raise FrameError("reference path needs >= 2 finite (x, y) points")
        base, self.rounded_corners = _round_corners(_merge_close(raw))
        pts = _densify(base, max_spacing)
        seg = np.diff(pts, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        if pts.shape[0] < 2 or np.any(length < 1e-6):
            raise FrameError("reference path has repeated points")
        self.points = pts
        self.seg = seg
        self.seg_len = length
        self.s_vertex = np.r_[0.0, np.cumsum(length)]
        self.length = float(self.s_vertex[-1])
        tang = seg / length[:, None]
        seg_heading = np.unwrap(np.arctan2(tang[:, 1], tang[:, 0]))
        # vertex heading: mean of the adjacent segments' headings (continuous heading(s))
        vh = np.empty(len(pts))
        vh[0], vh[-1] = seg_heading[0], seg_heading[-1]
        vh[1:-1] = 0.5 * (seg_heading[:-1] + seg_heading[1:])
        self.heading_vertex = vh
        turn = np.diff(seg_heading)
        # normals at vertices: bisector scaled so that offset lines stay parallel (1/cos(turn/2))
        nv = np.stack([-np.sin(vh), np.cos(vh)], axis=1)
        scale = np.ones(len(pts))
        scale[1:-1] = 1.0 / np.cos(0.5 * turn)
        self.normal_vertex = nv * scale[:, None]
        self.kappa_vertex = _curvature(base, self.s_vertex)
        self.seg_band = _local_band(self.s_vertex, self.kappa_vertex, turn, length, band)
        self.band = float(self.seg_band.max())          # the widest: bounds, hash and messages
        self._seg = _Segments.of(self)
        self._guess_flat: np.ndarray | None = None     # spatial hash, built on the first projection
        self._bbox_lo = pts.min(axis=0) - self.band - _CELL      # no valid point lies outside this box
        self._bbox_hi = pts.max(axis=0) + self.band + _CELL

    # ---------------------------------------------------------------- hash for the projection
    def _build_hash(self) -> None:
        """Nearest segment per 1 m cell around the path (lazily: frames that only map (s, d) -> (x, y),
        like the lane-chain frames of the prediction tables, never need it)."""
        lo, hi = self._bbox_lo, self._bbox_hi
        self._origin = lo
        shape = np.ceil((hi - lo) / _CELL).astype(int) + 1
        self._shape = shape
        gx = lo[0] + _CELL * (np.arange(shape[0]) + 0.5)
        gy = lo[1] + _CELL * (np.arange(shape[1]) + 0.5)
        guess = np.full((shape[0], shape[1]), -1, dtype=np.int64)
        mid = 0.5 * (self.points[:-1] + self.points[1:])
        # nearest segment midpoint per cell (a k-d tree: brute force took 0.1 s for a 600 m path), none
        # beyond the band and two cells
        cx, cy = np.meshgrid(gx, gy, indexing="ij")
        cells = np.stack([cx.ravel(), cy.ravel()], axis=1)
        limit = self.band + 2 * _CELL + 1.0
        dist, best = cKDTree(mid).query(cells, k=1, distance_upper_bound=limit * (1 + 1e-9))
        best = np.where(np.isfinite(dist) & (dist <= limit), best, -1).astype(np.int64)
        guess.ravel()[:] = best
        self._guess_flat = guess.ravel()

    # ---------------------------------------------------------------- conversions

    def may_contain(self, bbox: tuple[float, float, float, float]) -> bool:
        """Can a point of the box (x_min, y_min, x_max, y_max) lie within the band? False only when the
        box is wholly outside the band's bounding box (a cheap test before projecting)."""
        lo = self._bbox_lo
        hi = self._bbox_hi
        return not (bbox[2] < lo[0] or bbox[0] > hi[0] or bbox[3] < lo[1] or bbox[1] > hi[1])

    def warm(self) -> None:
        """Build the projection's spatial hash now (a process does this at start-up, not in a cycle)."""
        if self._guess_flat is None:
            self._build_hash()

    def _guesses(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """(indices of the points near the path or None for all of them, their hashed segment guess)."""
        if self._guess_flat is None:
            self._build_hash()
        with np.errstate(invalid="ignore"):
            fx = np.floor((x - self._origin[0]) * (1.0 / _CELL))
            fy = np.floor((y - self._origin[1]) * (1.0 / _CELL))
            inside = (fx >= 0) & (fy >= 0) & (fx < self._shape[0]) & (fy < self._shape[1])   # NaN: False
        if inside.all():
            idx = None
            g = self._guess_flat[fx.astype(np.int64) * int(self._shape[1]) + fy.astype(np.int64)]
        else:
            idx = np.nonzero(inside)[0]
            g = self._guess_flat[fx[idx].astype(np.int64) * int(self._shape[1]) + fy[idx].astype(np.int64)]
        ok = g >= 0
        if not ok.all():
            idx = np.nonzero(ok)[0] if idx is None else idx[ok]
            g = g[ok]
        return idx, g

    def to_curvilinear(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, d, valid) for points (x, y); invalid points get NaN."""
        x, y, shape = _flat_points(x, y)
        idx, g = self._guesses(x, y)
        s_out = np.full(x.shape[0], np.nan)
        d_out = np.full(x.shape[0], np.nan)
        if g.size:
            xs, ys = (x, y) if idx is None else (x[idx], y[idx])
            sel, s_sel, d_sel = _project(self._seg, xs, ys, g, 0, len(self.seg_len) - 1)
            sel = sel if idx is None else idx[sel]
            s_out[sel] = s_sel
            d_out[sel] = d_sel
        valid_out = np.isfinite(s_out)
        return s_out.reshape(shape), d_out.reshape(shape), valid_out.reshape(shape)

    def project(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) or FrameError if any point is off the path (outside the band or beyond the ends)."""
        s, d, ok = self.to_curvilinear(x, y)
        if not np.all(ok):
            bad = np.argwhere(~np.atleast_1d(ok))[0][0]
            xs = np.atleast_1d(np.broadcast_to(np.asarray(x, dtype=float), np.shape(ok)))
            ys = np.atleast_1d(np.broadcast_to(np.asarray(y, dtype=float), np.shape(ok)))
            raise FrameError(f"point ({xs.ravel()[bad]:.2f}, {ys.ravel()[bad]:.2f}) is off the reference path "
                             f"(beyond its ends or more than {self.band:.1f} m away)")
        return s, d

    def to_cartesian(self, s, d) -> tuple[np.ndarray, np.ndarray]:
        """Inverse map; s outside [0, length] is extrapolated along the end segments."""
        s = np.asarray(s, dtype=float)
        d = np.asarray(d, dtype=float)
        i = np.clip(np.searchsorted(self.s_vertex, s, side="right") - 1, 0, len(self.seg_len) - 1)
        # the segment's constants in one gather: point P, direction D, normal N0 and its change dN
        px, py, dx, dy, n0x, n0y, dnx, dny, _, _, s0, length, _ = np.take(self._seg.table, i, axis=-1)
        lam = (s - s0) / length
        return px + lam * dx + d * (n0x + lam * dnx), py + lam * dy + d * (n0y + lam * dny)

    def heading_at(self, s) -> np.ndarray:
        """θ_Γ(s), continuous (linear between vertex headings)."""
        return np.interp(s, self.s_vertex, self.heading_vertex)

    def curvature_at(self, s) -> np.ndarray:
        """κ_Γ(s), continuous (linear between vertex curvatures)."""
        return np.interp(s, self.s_vertex, self.kappa_vertex)

    def drift(self, s, x) -> np.ndarray:
        """How far across the path (in d) a point x metres along the tangent at s lies from where the flat
        model d + x sin(psi) puts it: -integral_0^x (θ_Γ(s + u) - θ_Γ(s)) du by Simpson's rule (exact on an
        arc to second order: -κ x^2 / 2)."""
        s, x = np.asarray(s, dtype=float), np.asarray(x, dtype=float)
        th0 = self.heading_at(s)
        return -x / 6.0 * (4.0 * (self.heading_at(s + 0.5 * x) - th0) + (self.heading_at(s + x) - th0))


class FrameSet:
    """Several frames (e.g. every lane of a map) projecting the same points in one vectorised pass."""

    def __init__(self, frames: list[CurvilinearFrame]) -> None:
        self.frames = list(frames)
        self.offsets = np.cumsum([0] + [len(f.seg_len) for f in self.frames])
        self._seg = _Segments.concat([f._seg for f in self.frames])
        self._lo = np.array([f._bbox_lo for f in self.frames]).reshape(-1, 2)
        self._hi = np.array([f._bbox_hi for f in self.frames]).reshape(-1, 2)

    def project(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, d, frames): (F, n) arrays of every point's (s, d) on every frame (NaN where invalid, as
        ``to_curvilinear``), and the indices of the frames on which some point may lie. Only frames whose
        band's bounding box holds a point are searched, so a map's many far lanes cost little."""
        x, y, _ = _flat_points(x, y)
        n = x.shape[0]
        F = len(self.frames)
        s_all = np.full((F, n), np.nan)
        d_all = np.full((F, n), np.nan)
        if n == 0 or F == 0:
            return s_all, d_all, np.zeros(0, dtype=np.int64)
        with np.errstate(invalid="ignore"):
            near = ((x[None, :] >= self._lo[:, :1]) & (x[None, :] <= self._hi[:, :1])
                    & (y[None, :] >= self._lo[:, 1:]) & (y[None, :] <= self._hi[:, 1:]))
        active = np.flatnonzero(near.any(axis=1))
        idx_p, g_p, counts = [], [], []
        for fi in active.tolist():
            idx, g = self.frames[fi]._guesses(x, y)
            idx_p.append(np.arange(n) if idx is None else idx)
            g_p.append(g + int(self.offsets[fi]))
            counts.append(g.size)
        if sum(counts):
            idx, g = np.concatenate(idx_p), np.concatenate(g_p)
            # per point: its frame and that frame's segment range
            which = np.repeat(active, counts)
            lo = np.take(self.offsets, which)
            hi = np.take(self.offsets, which + 1) - 1
            sel, s_sel, d_sel = _project(self._seg, x[idx], y[idx], g, lo, hi)
            s_all[which[sel], idx[sel]] = s_sel
            d_all[which[sel], idx[sel]] = d_sel
        return s_all, d_all, active


class _Segments:
    """Per-segment constants of the projection, as a struct of arrays (one gather per term per point)."""

    FIELDS = ("px", "py", "dx", "dy", "n0x", "n0y", "dnx", "dny", "qa", "dxn0", "s0", "length", "band")

    def __init__(self, **arrays: np.ndarray) -> None:
        self.__dict__.update(arrays)
        self.table = np.stack([arrays[k] for k in self.FIELDS])     # (12, segments): one gather per point

    @classmethod
    def of(cls, f: CurvilinearFrame) -> "_Segments":
        P, D, N0 = f.points[:-1], f.seg, f.normal_vertex[:-1]
        dN = f.normal_vertex[1:] - N0
        return cls(px=P[:, 0].copy(), py=P[:, 1].copy(), dx=D[:, 0].copy(), dy=D[:, 1].copy(),
                   n0x=N0[:, 0].copy(), n0y=N0[:, 1].copy(), dnx=dN[:, 0].copy(), dny=dN[:, 1].copy(),
                   qa=D[:, 0] * dN[:, 1] - D[:, 1] * dN[:, 0],          # D x dN
                   dxn0=D[:, 0] * N0[:, 1] - D[:, 1] * N0[:, 0],        # D x N0
                   s0=f.s_vertex[:-1].copy(), length=f.seg_len.copy(), band=f.seg_band.copy())

    @classmethod
    def concat(cls, tables: list["_Segments"]) -> "_Segments":
        return cls(**{k: np.concatenate([getattr(t, k) for t in tables]) for k in cls.FIELDS})


def _flat_points(x, y) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape == y.shape and x.ndim:
        return x.ravel(), y.ravel(), x.shape
    shape = np.broadcast_shapes(x.shape, y.shape) or (1,)
    return np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel(), shape


def _project(seg: _Segments, x: np.ndarray, y: np.ndarray, g: np.ndarray, lo, hi):
    """Project points on the segments near their guesses g (clipped to [lo, hi], scalars or per point).

    The point lies on the normal line through P + λ D, with the normal interpolated between the vertex
    normals: (w - λ D) x (N0 + λ dN) = 0, a quadratic in λ per candidate segment; the valid root with
    the least |d| within that segment's band wins. Returns (indices of the points that have one, s, d).
    """
    with np.errstate(divide="ignore", invalid="ignore"):       # NaN/inf roots are rejected below
        return _project_points(seg, x, y, g, lo, hi)


def _project_points(seg: _Segments, x, y, g, lo, hi):
    """The body of ``_project`` (under its np.errstate)."""
    scalar = np.isscalar(lo)
    lo_c = lo if scalar else lo[:, None]
    hi_c = hi if scalar else hi[:, None]
    cand = np.minimum(np.maximum(g[:, None] + _OFFSETS[None, :], lo_c), hi_c)
    # one gather of every per-segment constant (rows of seg.table) for all candidates
    px, py, dx, dy, n0x, n0y, dnx, dny, qa, dxn0, s0, length, band = np.take(seg.table, cand, axis=1)
    wx = x[:, None] - px
    wy = y[:, None] - py
    qb = dxn0 - (wx * dny - wy * dnx)
    qc = wy * n0x - wx * n0y
    lam = _quadratic_root(qa, qb, qc)
    nx = n0x + lam * dnx
    ny = n0y + lam * dny
    rx = wx - lam * dx
    ry = wy - lam * dy
    dd = (rx * nx + ry * ny) / (nx * nx + ny * ny)
    valid = (lam >= -1e-9) & (lam <= 1 + 1e-9)          # NaN: False
    # beyond the path's ends only by rounding
    valid[:, 0] |= (cand[:, 0] == lo) & (lam[:, 0] < 0) & (lam[:, 0] > -1e-6)
    valid[:, -1] |= (cand[:, -1] == hi) & (lam[:, -1] > 1) & (lam[:, -1] < 1 + 1e-6)
    add = np.abs(dd)
    valid &= add <= band
    score = np.where(valid, add, np.inf)
    j = np.argmin(score, axis=1)
    rows = np.arange(len(g))
    flat = rows * cand.shape[1] + j
    good = np.isfinite(np.take(score, flat))
    rr = rows[good]
    at = flat[good]
    return rr, np.take(s0, at) + np.minimum(np.maximum(np.take(lam, at), 0.0), 1.0) * np.take(length, at), \
        np.take(dd, at)


def _quadratic_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The root of a λ^2 + b λ + c = 0 nearest to [0, 1] (the linear case when a ~ 0). Divisions by zero
    give inf/NaN roots: the caller runs it under np.errstate and rejects them."""
    disc = b * b - 4 * a * c
    # numerically stable pair of roots
    qq = -0.5 * (b + np.copysign(np.sqrt(np.maximum(disc, 0.0)), b))
    r1 = qq / a
    r2 = c / qq
    # distance of a root to [0, 1] (NaN for a NaN root: never preferred over a number)
    d1 = np.maximum(np.maximum(-r1, r1 - 1.0), 0.0)
    d2 = np.maximum(np.maximum(-r2, r2 - 1.0), 0.0)
    quad = np.where((d1 <= d2) | np.isnan(d2), r1, r2)
    quad[disc < 0] = np.nan
    small = np.abs(a) < 1e-12 * np.maximum(1.0, np.abs(b))
    if small.any():
        quad = np.where(small, -c / b, quad)
    return quad


MERGE = 0.25            # [m] points closer than this to the last kept one are dropped (spacing must not matter)
ROUND_TURN = math.radians(20.0)   # vertices turning more than this are rounded ...
ROUND_RADIUS = 15.0               # [m] ... to about this radius where the path leaves room ...
ARC_STEP = math.radians(5.0)      # ... in steps of at most this much turn
SMOOTH = 2.0            # [m] window of the curvature's moving average (a given vertex's turn is spread over it)
BAND_FACTOR = 0.5       # of the local radius of curvature, and of where neighbouring normals cross


def _merge_close(pts: np.ndarray) -> np.ndarray:
    """The polyline without points closer than MERGE to the previous kept one (the last point kept)."""
    keep = [0]
    for i in range(1, len(pts) - 1):
        if math.hypot(*(pts[i] - pts[keep[-1]])) >= MERGE:
            keep.append(i)
    if math.hypot(*(pts[-1] - pts[keep[-1]])) < MERGE and len(keep) > 1:
        keep.pop()
    keep.append(len(pts) - 1)
    out = pts[keep]
    if len(out) < 2 or math.hypot(*(out[-1] - out[0])) < 1e-6:
        raise FrameError("reference path shorter than its point spacing")
    return out


def _round_corners(pts: np.ndarray) -> tuple[np.ndarray, int]:
    """Vertices that turn by more than ROUND_TURN replaced by a smooth curve (a cubic Hermite segment
    tangent to the path on both sides, over up to ROUND_RADIUS tan(turn / 2) of path before and after, and at
    most 45 % of the way to the next such vertex or end), and how many were rounded."""
    if len(pts) < 3:
        return pts, 0
    d = np.diff(pts, axis=0)
    s = np.r_[0.0, np.cumsum(np.hypot(d[:, 0], d[:, 1]))]
    head = np.arctan2(d[:, 1], d[:, 0])
    turn = np.array([math.remainder(float(head[i] - head[i - 1]), 2 * math.pi) for i in range(1, len(pts) - 1)])
    sharp = np.flatnonzero(np.abs(turn) > ROUND_TURN) + 1
    if sharp.size == 0:
        return pts, 0
    marks = np.r_[0.0, s[sharp], s[-1]]
    pieces, last = [], 0.0
    for n, i in enumerate(sharp.tolist()):
        t = min(ROUND_RADIUS * math.tan(0.5 * abs(turn[i - 1])), 0.45 * (marks[n + 1] - marks[n]),
                0.45 * (marks[n + 2] - marks[n + 1]))
        a, b = s[i] - t, s[i] + t
        pieces.append(_polyline_between(pts, s, last, a))
        pieces.append(_hermite(_point_at(pts, s, a), _direction_at(pts, s, a), _point_at(pts, s, b),
                               _direction_at(pts, s, b), abs(turn[i - 1])))
        last = b
    pieces.append(_polyline_between(pts, s, last, s[-1]))
    out = np.vstack(pieces)
    keep = np.r_[True, np.hypot(*np.diff(out, axis=0).T) > 1e-6]
    return out[keep], int(sharp.size)


def _point_at(pts: np.ndarray, s: np.ndarray, at: float) -> np.ndarray:
    return np.array([np.interp(at, s, pts[:, 0]), np.interp(at, s, pts[:, 1])])


def _direction_at(pts: np.ndarray, s: np.ndarray, at: float) -> np.ndarray:
    i = int(np.clip(np.searchsorted(s, at, side="right") - 1, 0, len(pts) - 2))
    d = pts[i + 1] - pts[i]
    return d / math.hypot(*d)


def _polyline_between(pts: np.ndarray, s: np.ndarray, a: float, b: float) -> np.ndarray:
    inner = (s > a) & (s < b)
    return np.vstack([_point_at(pts, s, a)[None, :], pts[inner], _point_at(pts, s, b)[None, :]])


def _hermite(p0: np.ndarray, u0: np.ndarray, p1: np.ndarray, u1: np.ndarray, turn: float) -> np.ndarray:
    """The cubic Hermite curve from p0 (direction u0) to p1 (direction u1), sampled every ARC_STEP of turn."""
    m = math.hypot(*(p1 - p0))
    u = np.linspace(0.0, 1.0, max(int(math.ceil(turn / ARC_STEP)), 2) + 1)[:, None]
    h00, h10, h01, h11 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u, -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
    return h00 * p0 + h10 * m * u0 + h01 * p1 + h11 * m * u1


def _curvature(base: np.ndarray, s_vertex: np.ndarray) -> np.ndarray:
    """Curvature at the vertices: each given vertex's turn over its mean adjacent length, interpolated along
    s and averaged over SMOOTH metres (so that neither the points' spacing nor densifying matters)."""
    rseg = np.diff(base, axis=0)
    rlen = np.hypot(rseg[:, 0], rseg[:, 1])
    kv_raw = np.zeros(len(base))
    if len(base) > 2:
        rturn = np.diff(np.unwrap(np.arctan2(rseg[:, 1], rseg[:, 0])))
        kv_raw[1:-1] = rturn / (0.5 * (rlen[:-1] + rlen[1:]))
        kv_raw[0], kv_raw[-1] = kv_raw[1], kv_raw[-2]
    k = np.interp(s_vertex, np.r_[0.0, np.cumsum(rlen)], kv_raw)
    integral = np.r_[0.0, np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(s_vertex))]
    lo = np.clip(s_vertex - 0.5 * SMOOTH, 0.0, s_vertex[-1])
    hi = np.clip(s_vertex + 0.5 * SMOOTH, 0.0, s_vertex[-1])
    width = np.maximum(hi - lo, 1e-9)
    return (np.interp(hi, s_vertex, integral) - np.interp(lo, s_vertex, integral)) / width


def _local_band(s_vertex: np.ndarray, kappa: np.ndarray, turn: np.ndarray, length: np.ndarray,
                widest: float) -> np.ndarray:
    """Per segment, how far from the path points project exactly: BAND_FACTOR of the least radius of
    curvature within ``widest`` metres along the path, and of where the interpolated normals of its own
    two vertices cross; at most ``widest``."""
    cross = np.full(len(length) + 1, np.inf)                   # per vertex: segment length / turn
    with np.errstate(divide="ignore"):
        cross[1:-1] = np.minimum(length[:-1], length[1:]) / np.abs(turn)
    mid = 0.5 * (s_vertex[:-1] + s_vertex[1:])
    lo = np.searchsorted(s_vertex, mid - widest, side="left")
    hi = np.searchsorted(s_vertex, mid + widest, side="right")
    peak = _range_max(np.abs(kappa), lo, np.maximum(hi, lo + 1))             # within widest of each segment
    with np.errstate(divide="ignore"):
        radius = np.where(peak > 1e-9, 1.0 / peak, np.inf)
    near = np.minimum(cross[:-1], cross[1:])
    return np.minimum(widest, BAND_FACTOR * np.minimum(radius, near))


def _range_max(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max(values[lo:hi]) for every pair (hi > lo), by a sparse table of power-of-two windows."""
    levels = [values]
    while 2 ** len(levels) <= len(values):
        w = 2 ** (len(levels) - 1)
        prev = levels[-1]
        levels.append(np.maximum(prev[:-w], prev[w:]))
    span = hi - lo
    lvl = np.floor(np.log2(span)).astype(int)
    out = np.empty(len(lo))
    for j in np.unique(lvl):
        m = lvl == j
        tab = levels[j]
        out[m] = np.maximum(tab[lo[m]], tab[hi[m] - 2 ** j])
    return out


def _densify(pts: np.ndarray, max_spacing: float) -> np.ndarray:
    if pts.ndim != 2 or len(pts) < 2:
        return pts
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(math.hypot(*(b - a)) / max_spacing)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)
