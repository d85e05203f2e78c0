"""A lock-step closed loop for gateway tests: python-can virtual bus (in-process), the real Gateway, the
vehicle side sending frames per the CAN contract, a kinematic vehicle executing GatewayCommand."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Callable

import can

from gateway.app import Gateway
from gateway.codec import Codec
from gateway.config import BudgetMode, Config, ZenohConfig
from hil_sim.frames import InputSender, read_outputs, signing_codecs
from hil_sim.vehicle import VehicleModel
from tests.scenes import lane_trajectory

_ids = itertools.count()


@dataclass
class Loop:
    map_name: str = "straight_2lane_shoulder"
    lane: str = "right"
    s0: float = 30.0
    v0: float = 8.0
    accel: float = 0.0                       # the planner's constant acceleration
    obstacles: list = field(default_factory=list)   # dicts of ObjectData signals (without ListId/ObjIndex)
    config: Config | None = None
    send_ego: bool = True
    send_objects: bool = True
    send_traj: bool = True
    planner: Callable[["Loop"], object] | None = None     # the intended trajectory from the loop's state
    verifier: object = None                                # a Verifier for the gateway (None: its own)
    signed: bool = True                                    # SecOC on every frame (simulation keys)

    def __post_init__(self) -> None:
        self.channel = f"fsgw-test-{next(_ids)}"
        self.gw_bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False,
                              ignore_config=True)
        self.sim_bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False,
                               ignore_config=True)
        # lock-step: the budget is the verifier's work model, so that a test's run is the same on any machine
        cfg = self.config or Config(map_path=f"sample:{self.map_name}", zenoh=ZenohConfig(enabled=False),
                                    budget_mode=BudgetMode.MODELLED)
        self.cfg = replace(cfg, map_path=f"sample:{self.map_name}")
        self.t = 1000.0
        gw_codec, self.codec = signing_codecs() if self.signed else (Codec(), Codec())
        self.gw = Gateway(self.gw_bus, self.cfg, codec=gw_codec, clock=lambda: self.t, verifier=self.verifier)
        self.road = self.gw.verifier.road
        ln = self.road.lanes[self.lane]
        x, y = ln.frame.to_cartesian(self.s0, 0.0)
        self.vehicle = VehicleModel(float(x), float(y), float(ln.frame.heading_at(self.s0)), self.v0)
        self.sender = InputSender(self.sim_bus, self.codec)
        self.k = 0
        self.outputs = []
        self.commands = []

    def ms(self) -> int:
        return int(self.t * 1000) & 0xFFFFFFFF

    def planned(self):
        if self.planner is not None:
            return self.planner(self)
        ln = self.road.lanes[self.lane]
        s, _, _ = ln.frame.to_curvilinear(self.vehicle.x, self.vehicle.y)
        return lane_trajectory(ln, float(s[0]), self.vehicle.v, self.accel, duration=5.0, v_max=25.0)

    def send_inputs(self) -> None:
        veh = self.vehicle
        if self.send_ego:
            self.sender.ego(self.ms(), veh.x, veh.y, veh.yaw, veh.v, veh.a, veh.v * veh.kappa, veh.kappa)
        if self.send_objects:
            self.sender.objects(self.ms(), self.obstacles)
        if self.send_traj and self.k % 2 == 0:
            self.sender.trajectory(self.ms(), self.planned())

    def cycle(self, inject=()) -> dict:
        """Inputs (plus ``inject`` frames), one gateway cycle, then the vehicle moves one period."""
        self.send_inputs()
        for f in inject:
            self.sim_bus.send(f)
        self.gw.step(self.t)
        outs = read_outputs(self.sim_bus, self.codec, self.t)
        self.outputs += outs
        cmd = [o for o in outs if o.name == "GatewayCommand"]
        assert len(cmd) == 1, "exactly one GatewayCommand per cycle"
        c = cmd[0].signals
        self.commands.append(c)
        self.vehicle.step(c["AccelRequest"], c["CurvatureRequest"], self.cfg.period_s)
        self.t += self.cfg.period_s
        self.k += 1
        return c

    def run(self, n: int) -> list[dict]:
        return [self.cycle() for _ in range(n)]

    def warm(self, n: int = 6):
        """Run until the first verified trajectory is executed (a first verification that misses its budget
        takes a few more cycles); returns the trajectory in execution."""
        cmds = self.run(n)
        for _ in range(40):
            if mode_names(cmds)[-1] == "NOMINAL":
                break
            cmds = [self.cycle()]
        assert mode_names(cmds)[-1] == "NOMINAL"
        return self.gw.active

    def close(self) -> None:
        self.gw.close()
        self.gw_bus.shutdown()
        self.sim_bus.shutdown()


def static(x: float, y: float, obj_id: int = 1, length: float = 4.0, width: float = 2.0) -> dict:
    return {"ObjId": obj_id, "ObjClass": 6, "PosX": x, "PosY": y, "Yaw": 0.0, "Speed": 0.0, "LonAccel": 0.0,
            "Length": length, "Width": width}


def car(x: float, y: float, v: float, obj_id: int = 2, yaw: float = 0.0) -> dict:
    return {"ObjId": obj_id, "ObjClass": 1, "PosX": x, "PosY": y, "Yaw": yaw, "Speed": v, "LonAccel": 0.0,
            "Length": 4.5, "Width": 1.9}


def mode_names(cmds) -> list[str]:
    return [("STANDSTILL", "NOMINAL", "FAILSAFE")[int(c["Mode"])] for c in cmds]


def front_x(loop: Loop) -> float:
    vp = loop.cfg.params.vehicle
    return loop.vehicle.x + math.cos(loop.vehicle.yaw) * (vp.length - vp.rear_overhang)
