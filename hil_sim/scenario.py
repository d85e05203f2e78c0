"""Scenario files (TOML, documented in hil_sim/scenarios/README.md) and seeded randomized families."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from verifier import MapRef, load_road_map, sample_map_path

from .traffic import CutIn, IDMAgent, LeaderBrake, OvertakingCutIn, Pedestrian, Replayed, Scripted, Static

SCENARIO_DIR = Path(__file__).with_name("scenarios")
AGENT_TYPES = ("static", "scripted", "idm", "cut_in", "overtaking_cut_in", "leader_brake", "pedestrian")


class ScenarioError(ValueError):
    pass


@dataclass
class Scenario:
    name: str
    map: str
    duration: float
    ego: dict
    planner: dict
    agents: list
    sensor: dict = field(default_factory=dict)
    expect: dict = field(default_factory=dict)
    seed: int = 0
    description: str = ""

    @property
    def map_ref(self) -> MapRef:
        """``map``: a sample map's bare name or a map file (``.json``)."""
        return MapRef.parse(self.map, bare_is_sample=True)

    def road(self):
        return self.map_ref.load()


EXPECT_KEYS = ("collision", "final_lane", "failsafe_lane", "final_mode", "stop_before_x", "min_interventions")


def unmet_expectations(sc: Scenario, r) -> list[str]:
    """The scenario's ``[expect]`` entries that run result ``r`` does not meet, each said in words."""
    bad = []
    e = sc.expect
    if "collision" in e and bool(e["collision"]) != r.collision:
        bad.append(f"collision {r.collision}")
    if "final_lane" in e and r.final.get("lane") != e["final_lane"]:
        bad.append(f"final lane {r.final.get('lane')} (expected {e['final_lane']})")
    if "failsafe_lane" in e:                  # where the (last) fail-safe manoeuvre took the ego
        last = r.failsafe_lanes[-1] if r.failsafe_lanes else None
        if last != e["failsafe_lane"]:
            bad.append(f"last fail-safe manoeuvre ended in {last or 'no fail-safe manoeuvre'} "
                       f"(expected {e['failsafe_lane']})")
    if "final_mode" in e and e["final_mode"] == "standstill" and r.final["v"] > 0.1:
        bad.append(f"not at standstill (v = {r.final['v']:.2f})")
    if "stop_before_x" in e:
        front = r.final["x"] + math.cos(r.final["yaw"]) * (4.5 - 0.75)
        if front > e["stop_before_x"]:
            bad.append(f"front at x = {front:.2f} beyond {e['stop_before_x']}")
    if "min_interventions" in e and r.interventions < e["min_interventions"]:
        bad.append(f"interventions {r.interventions} < {e['min_interventions']}")
    return bad


def load_scenario(name_or_path: str) -> Scenario:
    p = Path(name_or_path)
    if not p.exists():
        p = SCENARIO_DIR / f"{name_or_path}.toml"
    if not p.exists():
        have = sorted(q.stem for q in SCENARIO_DIR.glob("*.toml"))
        raise ScenarioError(f"no scenario {name_or_path!r}; library: {', '.join(have)}")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: {exc}") from exc
    return parse_scenario(data, p.stem)


def parse_scenario(d: dict[str, Any], default_name: str = "scenario") -> Scenario:
    for key in ("map", "ego", "planner"):
        if key not in d:
            raise ScenarioError(f"{default_name}: missing key {key!r}")
    agents = d.get("agents", [])
    for i, a in enumerate(agents):
        if a.get("type") not in AGENT_TYPES:
            raise ScenarioError(f"{default_name}: agents[{i}].type must be one of {AGENT_TYPES}")
    unknown = sorted(set(d.get("expect", {})) - set(EXPECT_KEYS))
    if unknown:                               # a misspelt expectation would silently check nothing
        raise ScenarioError(f"{default_name}: unknown expect key(s) {unknown}; known: {', '.join(EXPECT_KEYS)}")
    ego = d["ego"]
    for k in ("lane", "s", "v"):
        if k not in ego:
            raise ScenarioError(f"{default_name}: ego.{k} missing")
    return Scenario(d.get("name", default_name), d["map"], float(d.get("duration", 10.0)), ego, d["planner"],
                    agents, d.get("sensor", {}), d.get("expect", {}), int(d.get("seed", 0)),
                    d.get("description", ""))


def library() -> list[str]:
    return sorted(q.stem for q in SCENARIO_DIR.glob("*.toml"))


def build_agents(sc: Scenario, road, world):
    out = []
    for i, a in enumerate(sc.agents):
        kind = a["type"]
        oid = int(a.get("id", i + 1))
        if kind == "static":
            out.append(Static(oid, 6, float(a["x"]), float(a["y"]), float(a.get("yaw", 0.0)), 0.0,
                              float(a.get("length", 4.0)), float(a.get("width", 2.0)),
                              appear_at=float(a.get("appear_at", 0.0))))
            continue
        if kind == "recorded":              # in-memory only (hil_sim.recorded_loop): a recorded track
            tr = a["track"]
            out.append(Replayed(oid, int(tr.obj_class), 0.0, 0.0, 0.0, 0.0, tr.length, tr.width, track=tr,
                                t_offset=float(a.get("t_offset", 0.0))))
            continue
        if kind == "pedestrian":
            out.append(Pedestrian(oid, 5, float(a["x"]), float(a["y"]), float(a.get("yaw", math.pi / 2)),
                                  float(a.get("v", 0.0)), 0.5, 0.5, t_start=float(a.get("t_start", 0.0)),
                                  walk_speed=float(a.get("speed", 1.5))))
            continue
        lane = a["lane"]
        common = dict(obj_id=oid, cls=int(a.get("cls", 1)), x=0.0, y=0.0, yaw=0.0, v=float(a.get("v", 10.0)),
                      lane=lane, s=float(a["s"]), d=float(a.get("d", 0.0)),
                      speed_limit=road.lanes[lane].speed_limit)
        if kind == "scripted":
            ag = Scripted(**common, profile=[tuple(p) for p in a.get("profile", [])])
        elif kind == "idm":
            ag = IDMAgent(**common, v_des=float(a.get("v_des", common["v"])))
        elif kind == "cut_in":
            ag = CutIn(**common, target=a["target"], t_start=float(a.get("t_start", 1.0)),
                       duration=float(a.get("duration", 2.0)), brake=float(a.get("brake", 0.0)))
        elif kind == "overtaking_cut_in":
            ag = OvertakingCutIn(**common, target=a["target"], t_start=math.inf,
                                 duration=float(a.get("duration", 1.5)), brake=float(a.get("brake", 0.0)),
                                 gap=float(a.get("gap", 10.0)), v_des=float(a.get("v_des", common["v"])),
                                 accel=float(a.get("accel", 0.0)))
        else:
            ag = LeaderBrake(**common, t_brake=float(a.get("t_brake", 2.0)), decel=float(a.get("decel", 8.0)))
        ag.place(world)
        out.append(ag)
    return out


# ------------------------------------------------------------------------------------- families
def family(name: str, seed: int) -> Scenario:
    """A seeded member of a randomized family described by hil_sim/scenarios/families/<name>.toml."""
    p = SCENARIO_DIR / "families" / f"{name}.toml"
    if not p.exists():
        have = sorted(q.stem for q in (SCENARIO_DIR / "families").glob("*.toml"))
        raise ScenarioError(f"no family {name!r}; have {', '.join(have)}")
    spec = tomllib.loads(p.read_text())
    rng = np.random.default_rng(seed)
    mp = spec["maps"][int(rng.integers(len(spec["maps"])))]
    road = load_road_map(sample_map_path(mp["name"]))
    ego = {"lane": mp["ego_lanes"][int(rng.integers(len(mp["ego_lanes"])))],
           "s": float(rng.uniform(*spec["ego"]["s"])), "v": float(rng.uniform(*spec["ego"]["v"]))}
    tr = spec["traffic"]
    n = int(rng.integers(tr["n"][0], tr["n"][1] + 1))
    agents = [_sample_agent(str(rng.choice(tr["types"], p=tr["weights"])), i + 1, tr, mp, road, ego, rng)
              for i in range(n)]
    planner = dict(spec["planner"], seed=seed)
    if planner.get("v_des") == "ego":          # cruise at the start speed rather than the speed limit
        planner["v_des"] = ego["v"]
    return Scenario(name=f"{name}#{seed}", map=mp["name"], duration=float(spec.get("duration", 12.0)), ego=ego,
                    planner=planner, agents=[a for a in agents if a], sensor=dict(spec.get("sensor", {})),
                    expect={}, seed=seed)


def _sample_agent(kind: str, oid: int, tr: dict, mp: dict, road, ego: dict, rng) -> dict | None:
    if kind == "overtaking_cut_in":
        return _overtaker(oid, tr, road, ego, rng)
    lane = mp["lanes"][int(rng.integers(len(mp["lanes"])))]
    ln = road.lanes[lane]
    s = float(min(ego["s"] + rng.uniform(*tr["ahead"]), ln.length - 10))
    if kind == "static":
        x, y = ln.frame.to_cartesian(s, float(rng.uniform(-0.5, 0.5)))
        return {"type": "static", "id": oid, "x": float(x), "y": float(y), "yaw": float(ln.frame.heading_at(s))}
    if kind == "pedestrian":
        side = float(rng.choice([-1.0, 1.0]))
        x, y = ln.frame.to_cartesian(s, side * (0.5 * ln.width + 1.0))
        return {"type": "pedestrian", "id": oid, "x": float(x), "y": float(y),
                "yaw": float(ln.frame.heading_at(s)) - side * math.pi / 2,
                "speed": float(rng.uniform(0.5, 2.0)), "t_start": float(rng.uniform(0, 4))}
    if kind == "leader_brake":
        decel = tr.get("decel")      # any braking is legal; a range keeps a benign family benign
        return {"type": "leader_brake", "id": oid, "lane": lane, "s": s,
                "v": float(rng.uniform(3, ln.speed_limit)), "t_brake": float(rng.uniform(0, 6)),
                **({"decel": float(rng.uniform(*decel))} if decel else {})}
    return {"type": "idm", "id": oid, "lane": lane, "s": s, "v": float(rng.uniform(2, ln.speed_limit)),
            "v_des": float(rng.uniform(0.5, 1.0) * ln.speed_limit)}


def _overtaker(oid: int, tr: dict, road, ego: dict, rng) -> dict | None:
    """A faster car from behind in a lane beside the ego's that cuts in ``gap`` ahead of it and brakes."""
    me = road.lanes[ego["lane"]]
    beside = [n for n in (me.left, me.right) if n and road.lanes[n].kind == "driving"
              and _same_direction(road, ego["lane"], n, ego["s"])]
    if not beside:
        return None
    lane = beside[int(rng.integers(len(beside)))]
    x, y = me.frame.to_cartesian(ego["s"] + float(rng.uniform(*tr["behind"])), 0.0)
    s = float(road.lanes[lane].frame.to_curvilinear(x, y)[0][0])
    top = road.lanes[lane].speed_limit * (1.0 + tr.get("speeding", 0.0))
    v = min(ego["v"] + float(rng.uniform(*tr["faster"])), top)
    return {"type": "overtaking_cut_in", "id": oid, "lane": lane, "s": max(s, 1.0), "v": v, "v_des": v,
            "accel": 0.0, "target": ego["lane"], "gap": float(rng.uniform(*tr["gap"])),
            "duration": float(rng.uniform(*tr["duration"])), "brake": float(rng.uniform(*tr["brake"]))}


def _same_direction(road, a: str, b: str, s: float) -> bool:
    fa, fb = road.lanes[a].frame, road.lanes[b].frame
    x, y = fa.to_cartesian(s, 0.0)
    sb = float(fb.to_curvilinear(x, y)[0][0])
    return math.cos(fa.heading_at(s) - fb.heading_at(sb)) > 0.0
