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

from verifier import load_road_map, sample_map_path

from .traffic import CutIn, IDMAgent, LeaderBrake, OvertakingCutIn, Pedestrian, Scripted, Static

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

    def road(self):
        if self.map.endswith(".json"):
            return load_road_map(self.map)
        return load_road_map(sample_map_path(self.map))


EXPECT_KEYS = ("collision", "final_lane", "failsafe_lane", "final_mode", "stop_before_x", "min_interventions")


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
    maps = spec["maps"]
    mp = maps[int(rng.integers(len(maps)))]
    road = load_road_map(sample_map_path(mp["name"]))
    ego_lane = mp["ego_lanes"][int(rng.integers(len(mp["ego_lanes"])))]
    lanes = mp["lanes"]
    s0 = float(rng.uniform(*spec["ego"]["s"]))
    v0 = float(rng.uniform(*spec["ego"]["v"]))
    agents = []
    n = int(rng.integers(spec["traffic"]["n"][0], spec["traffic"]["n"][1] + 1))
    for i in range(n):
        kind = rng.choice(spec["traffic"]["types"], p=spec["traffic"]["weights"])
        lane = lanes[int(rng.integers(len(lanes)))]
        ln = road.lanes[lane]
        s = float(min(s0 + rng.uniform(*spec["traffic"]["ahead"]), ln.length - 10))
        if kind == "static":
            x, y = ln.frame.to_cartesian(s, float(rng.uniform(-0.5, 0.5)))
            agents.append({"type": "static", "id": i + 1, "x": float(x), "y": float(y),
                           "yaw": float(ln.frame.heading_at(s))})
        elif kind == "pedestrian":
            side = float(rng.choice([-1.0, 1.0]))
            x, y = ln.frame.to_cartesian(s, side * (0.5 * ln.width + 1.0))
            agents.append({"type": "pedestrian", "id": i + 1, "x": float(x), "y": float(y),
                           "yaw": float(ln.frame.heading_at(s)) - side * math.pi / 2,
                           "speed": float(rng.uniform(0.5, 2.0)), "t_start": float(rng.uniform(0, 4))})
        elif kind == "leader_brake":
            agents.append({"type": "leader_brake", "id": i + 1, "lane": lane, "s": s,
                           "v": float(rng.uniform(3, ln.speed_limit)), "t_brake": float(rng.uniform(0, 6))})
        else:
            agents.append({"type": "idm", "id": i + 1, "lane": lane, "s": s,
                           "v": float(rng.uniform(2, ln.speed_limit)),
                           "v_des": float(rng.uniform(0.5, 1.0) * ln.speed_limit)})
    planner = dict(spec["planner"])
    planner["seed"] = seed
    return Scenario(f"{name}#{seed}", mp["name"], float(spec.get("duration", 12.0)),
                    {"lane": ego_lane, "s": s0, "v": v0}, planner, agents, dict(spec.get("sensor", {})), {}, seed)
