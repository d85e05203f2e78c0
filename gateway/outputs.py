"""What the gateway sends: GatewayCommand, the adopted trajectory (VerifiedTrajHeader + points) and
GatewayStatus, as the DBC lays them out."""

from __future__ import annotations

import enum
import math

import numpy as np

from verifier import Verdict

from .command import Command
from .faults import Fault
from .records import Stats
from .tx import Transmitter

MAX_VERIFIED_POINTS = 255     # NumPoints is 8 bits


class State(enum.IntEnum):
    STARTING = 0
    RUNNING = 1
    DEGRADED = 2
    FAULT = 3


def gateway_state(has_trajectory: bool, f: Fault) -> State:
    """STARTING until a trajectory was adopted, then RUNNING, DEGRADED with a fault, FAULT on the bus's."""
    if f & (Fault.TX_CONFLICT | Fault.BUS_ERROR):
        return State.FAULT
    if not has_trajectory:
        return State.STARTING
    return State.RUNNING if not f else State.DEGRADED


def send_command(tx: Transmitter, cmd: Command, stamp: int, now: float) -> bool:
    """GatewayCommand (after the FreshnessSync when one is due); False if the bus refused it."""
    tx.sync_freshness(now)
    return tx.send("GatewayCommand", {"TimestampMs": stamp, "Mode": int(cmd.mode), "TrajId": cmd.traj_id,
                                      "AccelRequest": cmd.accel, "CurvatureRequest": cmd.curvature})


def send_verified(tx: Transmitter, verdict: Verdict, traj_id: int, stamp: int) -> None:
    """The adopted trajectory and where its fail-safe part starts (the signals clipped to their ranges)."""
    tr = verdict.trajectory
    n = min(len(tr), MAX_VERIFIED_POINTS)
    tx.send("VerifiedTrajHeader", {"TimestampMs": stamp, "TrajId": traj_id, "NumPoints": n,
                                   "DtMs": int(round(tr.dt * 1000)),
                                   "FailSafeStartIndex": min(verdict.failsafe_start_index, MAX_VERIFIED_POINTS - 1),
                                   "Verdict": 0})
    # the signals of all points at once, as plain floats (a numpy scalar per signal and point was most of it)
    x, y, yaw = tr.x[:n].tolist(), tr.y[:n].tolist(), tr.yaw[:n].tolist()
    v, a = np.clip(tr.v[:n], -100, 100).tolist(), np.clip(tr.a[:n], -20, 20).tolist()
    kappa = np.clip(tr.kappa[:n], -0.3, 0.3).tolist()
    for i in range(n):
        tx.send("VerifiedTrajPoint", {"TrajId": traj_id, "PointIndex": i, "PosX": x[i], "PosY": y[i],
                                      "Yaw": math.remainder(yaw[i], 2 * math.pi), "Speed": v[i],
                                      "LonAccel": a[i], "Curvature": kappa[i]})


def send_status(tx: Transmitter, state: State, f: Fault, cycle_ms: float, stats: Stats) -> None:
    tx.send("GatewayStatus", {"State": int(state), "FaultFlags": int(f),
                              "CycleTimeUs": min(int(cycle_ms * 1e3), 2 ** 32 - 1),
                              "DeadlineMisses": stats.deadline_misses % 2 ** 32,
                              "Interventions": stats.interventions % 2 ** 32})
