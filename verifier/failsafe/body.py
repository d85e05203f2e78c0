"""The ego's footprint at a bounded heading to the path: how far each of the three circles' parts reaches
across and along the path. The circles (radius r) cover the footprint at any heading; a manoeuvre whose
lateral QP bounds the heading |psi| <= psi_cap needs only the parts' boxes at such headings, which are
narrower and shorter (VehicleParams.lateral_extent across; ``Body.behind`` / ``Body.ahead`` along). Along a
curved path a point d beside it covers 1 / (1 - kappa d) of arc length per metre (``along_the_arc``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import VehicleParams


@dataclass(frozen=True, eq=False)
class Body:
    """The footprint's reach at |heading to the path| <= psi_cap."""

    psi_cap: float
    across: float           # beside each circle centre [m]
    behind: np.ndarray      # (3,) per part: its least along-path offset from the rear axle [m]
    ahead: np.ndarray       # (3,) per part: its largest [m]


def body_at(vp: VehicleParams, offsets: np.ndarray, psi_cap: float) -> Body:
    """The Body of a vehicle whose circle centres lie ``offsets`` ahead of the rear axle: each part is its
    centre +- the section half length h along the body and +- w/2 across, turned by up to psi_cap; never
    beyond its circle."""
    cap = min(abs(psi_cap), 0.5 * math.pi)
    h, hw, r = vp.section_half_length, 0.5 * vp.width, vp.circle_radius
    fore = offsets + h                        # >= 0: the part's front edge ahead of the rear axle
    aft = offsets - h
    ahead = _furthest(fore, hw, cap)
    behind = np.where(aft >= 0.0, aft * math.cos(cap) - hw * math.sin(cap), -_furthest(-aft, hw, cap))
    ahead = np.minimum(ahead, offsets + r)
    behind = np.maximum(behind, offsets * math.cos(cap) - r)
    for a in (ahead, behind):
        a.setflags(write=False)
    return Body(psi_cap=cap, across=vp.lateral_extent(cap), behind=behind, ahead=ahead)


def _furthest(a: np.ndarray, hw: float, cap: float) -> np.ndarray:
    """max over |psi| <= cap of a cos psi + hw |sin psi| (a >= 0): a corner's reach along the path."""
    psi = np.minimum(cap, np.arctan2(hw, a))
    return a * np.cos(psi) + hw * np.sin(psi)


def along_the_arc(offsets: np.ndarray, kappa_d: float | np.ndarray, upper: bool) -> np.ndarray:
    """Tangential offsets as arc lengths of the path beside which they lie, |kappa d| <= ``kappa_d`` (the
    path's curvature times the point's distance from it): a metre along the tangent covers between
    1 / (1 + kappa d) and 1 / (1 - kappa d) of arc, to first order. ``upper``: the furthest forward each
    can land (else the furthest back)."""
    kd = np.minimum(np.abs(kappa_d), 0.5)
    longer, shorter = offsets / (1.0 - kd), offsets / (1.0 + kd)
    return np.maximum(longer, shorter) if upper else np.minimum(longer, shorter)
