"""Road model: lanes with centerline, width, driving direction, speed limit, neighbours, successors.

Map file format ``fsgw-road-map`` version 1 (JSON), documented in ``verifier/maps/README.md``.
The driving direction of a lane is the order of its centerline points.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from .errors import FrameError, RoadMapError
from .frame import ROUND_TURN, CurvilinearFrame

FORMAT = "fsgw-road-map"
VERSION = 1
LANE_KINDS = ("driving", "shoulder")
MAX_MAP_BYTES = 16 * 1024 * 1024


@dataclass(frozen=True, eq=False)
class Lane:
    """One lane. ``left``/``right`` are the adjacent lanes (any direction), ``successors`` continue it."""

    id: str
    centerline: np.ndarray
    width: float
    speed_limit: float
    kind: str = "driving"
    left: str | None = None
    right: str | None = None
    successors: tuple[str, ...] = ()
    _frame: list = field(default_factory=list, repr=False)

    @property
    def frame(self) -> CurvilinearFrame:
        """The lane's own curvilinear frame (arc length along its centerline), built once."""
        if not self._frame:
            self._frame.append(CurvilinearFrame(self.centerline, band=max(self.width, 4.0)))
        return self._frame[0]

    @property
    def length(self) -> float:
        return self.frame.length


@dataclass(frozen=True, eq=False)
class RoadMap:
    """A validated road map; lanes by id. ``repairs``: what the loader changed to make it usable."""

    name: str
    lanes: Mapping[str, Lane]
    repairs: tuple[str, ...] = ()

    def bounds(self, margin: float = 50.0) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of all centerlines, grown by ``margin``."""
        pts = np.vstack([lane.centerline for lane in self.lanes.values()])
        lo = pts.min(axis=0) - margin
        hi = pts.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def lane(self, lane_id: str) -> Lane:
        return self.lanes[lane_id]

    def same_direction(self, a: str, b: str) -> bool:
        """True if lane b runs in the same direction as lane a where they are adjacent."""
        la, lb = self.lanes[a], self.lanes[b]
        mid = la.centerline[len(la.centerline) // 2]
        s, _, ok = lb.frame.to_curvilinear(mid[0], mid[1])
        if not ok[0]:
            return False
        ha = float(la.frame.heading_at(la.frame.length / 2))
        hb = float(lb.frame.heading_at(s[0]))
        return math.cos(ha - hb) > 0.0

    def same_direction_neighbours(self, lane_id: str) -> list[str]:
        lane = self.lanes[lane_id]
        return [n for n in (lane.left, lane.right) if n is not None and self.same_direction(lane_id, n)]

    def chains_from(self, lane_id: str, min_length: float) -> list[tuple[str, ...]]:
        """Every successor chain starting at ``lane_id`` up to ``min_length`` metres (branching, acyclic)."""
        out: list[tuple[str, ...]] = []

        def walk(chain: tuple[str, ...], length: float) -> None:
            lane = self.lanes[chain[-1]]
            succ = [s for s in lane.successors if s not in chain]
            if length >= min_length or not succ:
                out.append(chain)
                return
            for s in succ:
                walk(chain + (s,), length + self.lanes[s].length)

        walk((lane_id,), self.lanes[lane_id].length)
        return out

    def chain_centerline(self, chain: Iterable[str]) -> np.ndarray:
        pts = []
        for i, lid in enumerate(chain):
            c = self.lanes[lid].centerline
            if i and np.hypot(*(c[0] - pts[-1][-1])) < 1e-6:
                c = c[1:]
            pts.append(c)
        return np.vstack(pts)

    def locate(self, x: float, y: float, yaw: float | None = None,
               heading_tolerance: float = math.pi / 2) -> list[tuple[str, float, float]]:
        """Lanes containing (x, y) as (lane id, arc length, lateral offset), nearest centerline first.

        With ``yaw`` only lanes whose direction is within ``heading_tolerance`` of it.
        """
        hits = []
        for lane in self.lanes.values():
            s, d, ok = lane.frame.to_curvilinear(x, y)
            if not ok[0] or abs(d[0]) > 0.5 * lane.width or s[0] < 0 or s[0] > lane.length:
                continue
            if yaw is not None:
                h = float(lane.frame.heading_at(s[0]))
                if abs(math.remainder(yaw - h, 2 * math.pi)) > heading_tolerance:
                    continue
            hits.append((lane.id, float(s[0]), float(d[0])))
        hits.sort(key=lambda h: abs(h[2]))
        return hits


# ------------------------------------------------------------------------------------ loading
def load_road_map(path: str | os.PathLike) -> RoadMap:
    """Read and validate a map file; every problem is a RoadMapError naming the key."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise RoadMapError(f"{p}: cannot read map file ({exc.strerror})") from exc
    if size > MAX_MAP_BYTES:
        raise RoadMapError(f"{p}: map file larger than {MAX_MAP_BYTES} bytes")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise RoadMapError(f"{p}: not UTF-8 text") from exc
    except json.JSONDecodeError as exc:
        raise RoadMapError(f"{p}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from exc
    return parse_road_map(data, source=str(p))


LANE_KEYS = {"id", "centerline", "width", "speed_limit", "kind", "left", "right", "successors"}


def parse_road_map(data: Any, source: str = "<map>") -> RoadMap:
    """Validate a decoded map document (see maps/README.md)."""
    name, raw = _document(data, source)
    lanes: dict[str, Lane] = {}
    for i, item in enumerate(raw):
        lane = _lane(item, f"{source}: lanes[{i}]", source)
        if lane.id in lanes:
            raise RoadMapError(f"{source}: lane {lane.id!r}: duplicate id")
        lanes[lane.id] = lane
    for lane in lanes.values():
        _check_links(lane, lanes, source)
    return RoadMap(name, lanes, _repairs(lanes))


def _document(data: Any, source: str) -> tuple[str, list]:
    """The map's name and its raw lane list, after the document's own keys are checked."""
    if not isinstance(data, dict):
        raise RoadMapError(f"{source}: top level must be an object")
    if data.get("format") != FORMAT:
        raise RoadMapError(f"{source}: format: expected {FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") != VERSION:
        raise RoadMapError(f"{source}: version: expected {VERSION}, got {data.get('version')!r}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise RoadMapError(f"{source}: name: expected a string")
    raw = data.get("lanes")
    if not isinstance(raw, list) or not raw:
        raise RoadMapError(f"{source}: lanes: expected a non-empty list")
    unknown_top = set(data) - {"format", "version", "name", "lanes", "description"}
    if unknown_top:
        raise RoadMapError(f"{source}: unknown key(s) {sorted(unknown_top)}")
    return name, raw


def _lane(item: Any, where: str, source: str) -> Lane:
    """One lane of the document, its geometry built and checked (its links are checked later)."""
    if not isinstance(item, dict):
        raise RoadMapError(f"{where}: expected an object")
    unknown = set(item) - LANE_KEYS
    if unknown:
        raise RoadMapError(f"{where}: unknown key(s) {sorted(unknown)}")
    lid = item.get("id")
    if not isinstance(lid, str) or not lid:
        raise RoadMapError(f"{where}.id: expected a non-empty string")
    where = f"{source}: lane {lid!r}"
    pts = _points(item.get("centerline"), f"{where}.centerline")
    width = _number(item.get("width"), f"{where}.width", 0.5, 20.0)
    limit = _number(item.get("speed_limit"), f"{where}.speed_limit", 0.1, 100.0)
    kind = item.get("kind", "driving")
    if kind not in LANE_KINDS:
        raise RoadMapError(f"{where}.kind: expected one of {LANE_KINDS}, got {kind!r}")
    for key in ("left", "right"):
        if item.get(key) is not None and not isinstance(item.get(key), str):
            raise RoadMapError(f"{where}.{key}: expected a lane id or null")
    succ = item.get("successors", [])
    if not isinstance(succ, list) or not all(isinstance(s, str) for s in succ):
        raise RoadMapError(f"{where}.successors: expected a list of lane ids")
    lane = Lane(id=lid, centerline=pts, width=width, speed_limit=limit, kind=kind, left=item.get("left"),
                right=item.get("right"), successors=tuple(succ))
    try:
        lane.frame  # noqa: B018 - builds and checks the geometry
    except FrameError as exc:
        raise RoadMapError(f"{where}.centerline: {exc}") from exc
    return lane


def _check_links(lane: Lane, lanes: Mapping[str, Lane], source: str) -> None:
    """The lane's neighbours and successors exist, and each successor starts where the lane ends."""
    for key in ("left", "right"):
        ref = getattr(lane, key)
        if ref is not None and ref not in lanes:
            raise RoadMapError(f"{source}: lane {lane.id!r}.{key}: unknown lane {ref!r}")
        if ref == lane.id:
            raise RoadMapError(f"{source}: lane {lane.id!r}.{key}: a lane cannot neighbour itself")
    for s in lane.successors:
        if s not in lanes:
            raise RoadMapError(f"{source}: lane {lane.id!r}.successors: unknown lane {s!r}")
        gap = float(np.hypot(*(lanes[s].centerline[0] - lane.centerline[-1])))
        if gap > 0.5:
            raise RoadMapError(f"{source}: lane {lane.id!r}.successors: {s!r} starts {gap:.2f} m from "
                               "the end of this lane (must be < 0.5 m)")


def _repairs(lanes: Mapping[str, Lane]) -> tuple[str, ...]:
    """What the geometry needed: sharp corners of a lane and sharp joints to a successor are rounded
    (CurvilinearFrame), which moves the path there by up to a few decimetres."""
    out = []
    for lane in lanes.values():
        if lane.frame.rounded_corners:
            out.append(f"lane {lane.id!r}: {lane.frame.rounded_corners} corner(s) turning more than "
                       f"{math.degrees(ROUND_TURN):.0f} degrees rounded")
        for succ in lane.successors:
            a, b = lane.centerline[-2:], lanes[succ].centerline[:2]
            turn = abs(math.remainder(math.atan2(*(b[1] - b[0])[::-1]) - math.atan2(*(a[1] - a[0])[::-1]),
                                      2 * math.pi))
            if turn > ROUND_TURN:
                out.append(f"lane {lane.id!r} -> {succ!r}: a joint turning {math.degrees(turn):.0f} degrees, "
                           "rounded along the routes through it")
    return tuple(out)


def _points(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) < 2:
        raise RoadMapError(f"{where}: expected a list of >= 2 [x, y] points")
    if len(value) > 100_000:
        raise RoadMapError(f"{where}: too many points")
    out = np.empty((len(value), 2))
    for j, p in enumerate(value):
        if not (isinstance(p, list) and len(p) == 2):
            raise RoadMapError(f"{where}[{j}]: expected [x, y]")
        for k in range(2):
            out[j, k] = _number(p[k], f"{where}[{j}][{k}]", -1e6, 1e6)
    steps = np.hypot(*np.diff(out, axis=0).T)
    if np.any(steps < 1e-3):
        raise RoadMapError(f"{where}: consecutive points closer than 1 mm")
    return out


def _number(value: Any, where: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise RoadMapError(f"{where}: expected a finite number, got {value!r}")
    if not (lo <= value <= hi):
        raise RoadMapError(f"{where}: {value} outside [{lo}, {hi}]")
    return float(value)


SAMPLE_PREFIX = "sample:"


@dataclass(frozen=True)
class MapRef:
    """Where a road map comes from: a sample map shipped in ``verifier/maps`` (by name) or a map file.
    Written as ``sample:NAME`` or as the file's path (a configuration's ``map.path``); a scenario's ``map``
    may also give a sample by its bare name."""

    sample: str | None = None
    path: Path | None = None

    @classmethod
    def parse(cls, ref: str, bare_is_sample: bool = False) -> "MapRef":
        """``sample:NAME``, a path, or (``bare_is_sample``: a scenario's form) NAME without ``.json``."""
        if ref.startswith(SAMPLE_PREFIX):
            return cls(sample=ref[len(SAMPLE_PREFIX):])
        if bare_is_sample and not ref.endswith(".json"):
            return cls(sample=ref)
        return cls(path=Path(ref))

    def __str__(self) -> str:
        return f"{SAMPLE_PREFIX}{self.sample}" if self.sample is not None else str(self.path)

    def file(self) -> Path:
        return sample_map_path(self.sample) if self.sample is not None else self.path

    def load(self) -> RoadMap:
        return load_road_map(self.file())


def sample_map_path(name: str) -> Path:
    """Path of a sample map shipped in ``verifier/maps`` (e.g. "straight_2lane_shoulder")."""
    maps = resources.files("verifier").joinpath("maps")      # package data, also from a wheel
    p = maps.joinpath(f"{name}.json")
    if not p.is_file():
        have = sorted(q.name[:-5] for q in maps.iterdir() if q.name.endswith(".json"))
        raise RoadMapError(f"no sample map {name!r}; have {have}")
    return Path(str(p))
