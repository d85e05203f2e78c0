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

from .errors import FrameError

_CELL = 1.0        # spatial hash cell [m]
_WINDOW = 2        # segments checked on each side of the hashed guess


class CurvilinearFrame:
    """A reference path with the curvilinear coordinates of Fig. 5."""

    def __init__(self, points: np.ndarray, band: float = 25.0, max_spacing: float = 1.0) -> None:
        raw = np.asarray(points, dtype=float)
        pts = _densify(raw, max_spacing)
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise FrameError("reference path needs >= 2 finite (x, y) points")
        seg = np.diff(pts, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(length < 1e-6):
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
        if np.any(np.abs(turn) > math.radians(30)):
            raise FrameError("reference path turns by more than 30 degrees at one vertex")
        # normals at vertices: bisector scaled so that offset lines stay parallel (1/cos(turn/2))
        nv = np.stack([-np.sin(vh), np.cos(vh)], axis=1)
        scale = np.ones(len(pts))
        scale[1:-1] = 1.0 / np.cos(0.5 * turn)
        self.normal_vertex = nv * scale[:, None]
        # curvature from the given polyline (densifying puts all of a vertex's turn on 1 m): turn over the
        # mean adjacent length at each given vertex, interpolated along s
        rseg = np.diff(raw, axis=0)
        rlen = np.hypot(rseg[:, 0], rseg[:, 1])
        kv_raw = np.zeros(len(raw))
        if len(raw) > 2:
            rturn = np.diff(np.unwrap(np.arctan2(rseg[:, 1], rseg[:, 0])))
            kv_raw[1:-1] = rturn / (0.5 * (rlen[:-1] + rlen[1:]))
            kv_raw[0], kv_raw[-1] = kv_raw[1], kv_raw[-2]
        self.kappa_vertex = np.interp(self.s_vertex, np.r_[0.0, np.cumsum(rlen)], kv_raw)
        kv = self.kappa_vertex
        kmax = max(float(np.max(np.abs(kv))) if len(kv) else 0.0,
                   float(np.max(np.abs(turn) / np.minimum(length[:-1], length[1:]))) if len(turn) else 0.0)
        self.band = float(min(band, 0.5 / kmax if kmax > 1e-9 else band))
        self._build_hash()

    # ---------------------------------------------------------------- hash for the projection
    def _build_hash(self) -> None:
        lo = self.points.min(axis=0) - self.band - _CELL
        hi = self.points.max(axis=0) + self.band + _CELL
        self._origin = lo
        shape = np.ceil((hi - lo) / _CELL).astype(int) + 1
        self._shape = shape
        gx = lo[0] + _CELL * (np.arange(shape[0]) + 0.5)
        gy = lo[1] + _CELL * (np.arange(shape[1]) + 0.5)
        guess = np.full((shape[0], shape[1]), -1, dtype=np.int64)
        mid = 0.5 * (self.points[:-1] + self.points[1:])
        # nearest segment midpoint per cell, in chunks (built once per frame)
        cx, cy = np.meshgrid(gx, gy, indexing="ij")
        cells = np.stack([cx.ravel(), cy.ravel()], axis=1)
        best = np.empty(len(cells), dtype=np.int64)
        bestd = np.empty(len(cells))
        chunk = max(1, 2_000_000 // max(1, len(mid)))
        for i in range(0, len(cells), chunk):
            c = cells[i:i + chunk]
            d2 = (c[:, None, 0] - mid[None, :, 0]) ** 2 + (c[:, None, 1] - mid[None, :, 1]) ** 2
            best[i:i + chunk] = np.argmin(d2, axis=1)
            bestd[i:i + chunk] = np.sqrt(d2[np.arange(len(c)), best[i:i + chunk]])
        best[bestd > self.band + 2 * _CELL + 1.0] = -1
        guess.ravel()[:] = best
        self._guess = guess
        self._build_segment_table()

    # ---------------------------------------------------------------- conversions
    def _build_segment_table(self) -> None:
        """Per-segment constants of the projection (struct of arrays: one gather per term per point)."""
        P, D, N0 = self.points[:-1], self.seg, self.normal_vertex[:-1]
        dN = self.normal_vertex[1:] - N0
        self._px, self._py = P[:, 0].copy(), P[:, 1].copy()
        self._dx, self._dy = D[:, 0].copy(), D[:, 1].copy()
        self._n0x, self._n0y = N0[:, 0].copy(), N0[:, 1].copy()
        self._dnx, self._dny = dN[:, 0].copy(), dN[:, 1].copy()
        self._qa = D[:, 0] * dN[:, 1] - D[:, 1] * dN[:, 0]          # D x dN
        self._dxn0 = D[:, 0] * N0[:, 1] - D[:, 1] * N0[:, 0]        # D x N0
        self._guess_flat = self._guess.ravel()
        self._window = np.arange(-_WINDOW, _WINDOW + 1)

    def to_curvilinear(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, d, valid) for points (x, y); invalid points get NaN.

        The point lies on the normal line n(λ) through P + λ D, with n interpolated between the vertex
        normals: (w - λ D) x (N0 + λ dN) = 0, a quadratic in λ per candidate segment near the hashed guess.
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        shape = np.broadcast_shapes(x.shape, y.shape) or (1,)
        x = np.broadcast_to(x, shape).ravel()
        y = np.broadcast_to(y, shape).ravel()
        n = x.shape[0]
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
        s_out = np.full(n, np.nan)
        d_out = np.full(n, np.nan)
        if not ok.all():
            idx = np.nonzero(ok)[0] if idx is None else idx[ok]
            g = g[ok]
        if g.size:
            px = x[:, None] if idx is None else x[idx, None]
            py = y[:, None] if idx is None else y[idx, None]
            nseg = len(self.seg_len)
            cand = g[:, None] + self._window[None, :]
            np.clip(cand, 0, nseg - 1, out=cand)
            wx = px - self._px[cand]
            wy = py - self._py[cand]
            dnx, dny = self._dnx[cand], self._dny[cand]
            n0x, n0y = self._n0x[cand], self._n0y[cand]
            qb = self._dxn0[cand] - (wx * dny - wy * dnx)
            qc = wy * n0x - wx * n0y
            lam = _quadratic_root(self._qa[cand], qb, qc)
            nx = n0x + lam * dnx
            ny = n0y + lam * dny
            rx = wx - lam * self._dx[cand]
            ry = wy - lam * self._dy[cand]
            dd = (rx * nx + ry * ny) / (nx * nx + ny * ny)
            with np.errstate(invalid="ignore"):
                valid = (lam >= -1e-9) & (lam <= 1 + 1e-9)          # NaN: False
                valid[:, 0] |= (cand[:, 0] == 0) & (lam[:, 0] < 0) & (lam[:, 0] > -1e-6)
                valid[:, -1] |= (cand[:, -1] == nseg - 1) & (lam[:, -1] > 1) & (lam[:, -1] < 1 + 1e-6)
                add = np.abs(dd)
                valid &= add <= self.band
            score = np.where(valid, add, np.inf)
            j = np.argmin(score, axis=1)
            rows = np.arange(len(g))
            good = np.isfinite(score[rows, j])
            rr = rows[good]
            jj = j[good]
            sel = rr if idx is None else idx[rr]
            seg_i = cand[rr, jj]
            s_out[sel] = self.s_vertex[seg_i] + np.clip(lam[rr, jj], 0.0, 1.0) * self.seg_len[seg_i]
            d_out[sel] = dd[rr, jj]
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

    def _locate(self, s) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(self.s_vertex, s, side="right") - 1, 0, len(self.seg_len) - 1)
        lam = (s - self.s_vertex[i]) / self.seg_len[i]
        return i, lam

    def to_cartesian(self, s, d) -> tuple[np.ndarray, np.ndarray]:
        """Inverse map; s outside [0, length] is extrapolated along the end segments."""
        s = np.asarray(s, dtype=float)
        d = np.asarray(d, dtype=float)
        i, lam = self._locate(s)
        n = self.normal_vertex[i] + lam[..., None] * (self.normal_vertex[i + 1] - self.normal_vertex[i])
        p = self.points[i] + lam[..., None] * self.seg[i] + d[..., None] * n
        return p[..., 0], p[..., 1]

    def heading_at(self, s) -> np.ndarray:
        """θ_Γ(s), continuous (linear between vertex headings)."""
        return np.interp(s, self.s_vertex, self.heading_vertex)

    def curvature_at(self, s) -> np.ndarray:
        """κ_Γ(s), continuous (linear between vertex curvatures)."""
        return np.interp(s, self.s_vertex, self.kappa_vertex)


def _quadratic_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The root of a λ^2 + b λ + c = 0 nearest to [0, 1] (the linear case when a ~ 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = -c / b
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        # numerically stable pair of roots
        qq = -0.5 * (b + np.copysign(sq, b))
        r1 = qq / a
        r2 = c / qq
        small = np.abs(a) < 1e-12 * np.maximum(1.0, np.abs(b))
        dist = lambda r: np.where(np.isfinite(r), np.abs(r - np.clip(r, 0, 1)), np.inf)  # noqa: E731
        quad = np.where(dist(r1) <= dist(r2), r1, r2)
        quad = np.where(disc < 0, np.nan, quad)
        return np.where(small, lin, quad)


def _densify(pts: np.ndarray, max_spacing: float) -> np.ndarray:
    if pts.ndim != 2 or len(pts) < 2:
        return pts
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(math.hypot(*(b - a)) / max_spacing)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)
