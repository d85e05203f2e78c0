"""The viewers' FleetStore: schema checks, derived events, bounded memory, and robustness to anything."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.dash import store as S
from gateway.dash.store import FleetStore
from gateway.dash.top import render


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def cycle(i: int, mode: str = "NOMINAL", faults=(), verdict: str = "VERIFIED", **kw) -> bytes:
    d = {"schema": 1, "vehicle_id": "v", "cycle": i, "t": 100 + 0.05 * i, "mode": mode, "verdict": verdict,
         "reason": "r", "time_to_react": 1.5 if verdict == "VERIFIED" else None, "faults": list(faults),
         "stages_ms": {"total": 2.0, "prediction": 0.5}, "cycle_ms": 3.0 + i % 7, "budget_ms": 30.0}
    d.update(kw)
    return json.dumps(d).encode()


def test_interventions_faults_and_timeline_are_derived_from_the_cycle_stream():
    clk = Clock()
    fs = FleetStore(clk)
    fs.liveliness("fsgw/v/alive", True)
    seq = ["NOMINAL"] * 5 + ["FAILSAFE"] * 3 + ["NOMINAL"] * 2 + ["FAILSAFE"] + ["STANDSTILL", "FAILSAFE"]
    for i, m in enumerate(seq):
        faults = ("DEADLINE_MISS",) if i in (3, 4) else ()
        assert fs.ingest("fsgw/v/diag/cycle", cycle(i, m, faults, "VERIFIED" if m == "NOMINAL" else "NOT_VERIFIED"))
    v = fs.snapshot()["vehicles"][0]
    assert v["state"] == "alive" and v["last"]["cycle"] == len(seq) - 1
    # NOMINAL -> FAILSAFE twice (STANDSTILL -> FAILSAFE is not an intervention, as in the gateway)
    assert v["interventions_total"] == 2
    assert [iv["cycle"] for iv in v["interventions"]] == [5, 10]
    assert v["interventions"][0]["time_to_react"] == 1.5          # of the trajectory in execution
    assert [(e["fault"], e["event"]) for e in v["fault_events"]] == [("DEADLINE_MISS", "raised"),
                                                                      ("DEADLINE_MISS", "cleared")]
    assert [seg[2] for seg in v["timeline"]] == ["NOMINAL", "FAILSAFE", "NOMINAL", "FAILSAFE", "STANDSTILL",
                                                 "FAILSAFE"]
    assert v["cycle_ms"]["median"] is not None and v["budget_ms"] == 30.0


def test_lost_on_liveliness_delete_and_on_silence():
    clk = Clock()
    fs = FleetStore(clk)
    fs.liveliness("fsgw/a/alive", True)
    fs.liveliness("fsgw/b/alive", True)
    fs.ingest("fsgw/a/diag/cycle", cycle(1))
    fs.ingest("fsgw/b/diag/cycle", cycle(1))
    clk.t = 1.0
    fs.liveliness("fsgw/a/alive", False)                          # token gone: lost at once
    states = {v["vid"]: v["state"] for v in fs.snapshot()["vehicles"]}
    assert states == {"a": "lost", "b": "alive"}
    clk.t = 1.0 + S.SILENT_LOST_S + 0.1                           # token still there but nothing received
    assert {v["vid"]: v["state"] for v in fs.snapshot()["vehicles"]}["b"] == "lost"
    fs.ingest("fsgw/b/diag/cycle", cycle(2))
    assert {v["vid"]: v["state"] for v in fs.snapshot()["vehicles"]}["b"] == "alive"


def test_memory_is_bounded_per_vehicle_and_in_vehicles():
    clk = Clock()
    fs = FleetStore(clk)
    for i in range(20000):
        clk.t = i * 0.05
        fs.ingest("fsgw/v/diag/cycle", cycle(i, ["NOMINAL", "FAILSAFE", "STANDSTILL"][i % 3],
                                             ("E2E_ERROR",) if i % 2 else ()))
    vv = fs.vehicles["v"]
    assert len(vv.series) == S.SERIES_LEN and len(vv.timeline) <= S.TIMELINE_LEN
    assert len(vv.fault_events) == S.EVENTS_LEN and len(vv.interventions) <= S.EVENTS_LEN
    assert vv.interventions_total == len(range(1, 20000, 3))     # every NOMINAL -> FAILSAFE
    for i in range(3 * S.MAX_VEHICLES):                         # a flood of alive vehicle ids
        fs.liveliness(f"fsgw/car{i}/alive", True)
    assert len(fs.vehicles) == S.MAX_VEHICLES
    assert fs.counters["too_many_vehicles"] > 0
    fs.liveliness("fsgw/car1/alive", False)                      # a lost one makes room for a new one
    fs.ingest("fsgw/newcomer/diag/cycle", cycle(1))
    assert "newcomer" in fs.vehicles and "car1" not in fs.vehicles


def test_trajectory_and_map_are_decimated_and_validated():
    fs = FleetStore(Clock())
    n = 2000
    doc = {"x": [float(i) for i in range(n)], "y": [0.0] * n, "failsafe_start_index": 1000, "time_to_react": 2.0,
           "maneuver": "brake", "t0": 1.0}
    assert fs.ingest("fsgw/v/diag/trajectory", json.dumps(doc).encode())
    tr = fs.snapshot()["vehicles"][0]["trajectory"]
    assert len(tr["intended"]) + len(tr["failsafe"]) <= S.MAX_POINTS + 1
    assert abs(tr["failsafe"][0][0] - 1000) <= n / S.MAX_POINTS    # the split point survives decimation
    lane = {"id": "l", "kind": "driving", "left": [[0, 1], [10, 1]], "right": [[0, -1], [10, -1], ["x", 2]]}
    assert fs.ingest("fsgw/v/diag/map", json.dumps({"lanes": [lane]}).encode())
    lanes = fs.lanes("v")
    assert lanes["map_rev"] == 1 and lanes["lanes"][0]["right"] == [[0.0, -1.0], [10.0, -1.0]]
    assert not fs.ingest("fsgw/v/diag/trajectory", json.dumps(dict(doc, y=[0.0])).encode())
    assert fs.counters["malformed"] == 1


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
                           lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=10), c, max_size=6),
                           max_leaves=30)
keys = st.sampled_from(["fsgw/v/diag/cycle", "fsgw/v/diag/status", "fsgw/v/diag/trajectory", "fsgw/v/diag/map",
                        "fsgw/v/alive", "fsgw/x/diag/other", "other/thing", "fsgw/" + "z" * 70 + "/diag/cycle"])


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(keys, json_values | st.binary(max_size=64)), max_size=12))
def test_anything_on_the_wire_never_raises_and_snapshots_stay_json(samples):
    fs = FleetStore(Clock())
    fs.ingest("fsgw/v/diag/cycle", cycle(1))
    for key, val in samples:
        body = val if isinstance(val, bytes) else json.dumps(val).encode()
        fs.ingest(key, body)
        if isinstance(val, dict):                                # also as a mutation of a valid record
            fs.ingest(key, json.dumps({**json.loads(cycle(2)), **val}).encode())
    snap = fs.snapshot()
    json.dumps(snap, allow_nan=False)                            # what the server streams
    render(snap)                                                 # what `fsgw top` prints
    assert sum(fs.counters[k] for k in ("accepted", "malformed", "oversized", "unknown_key", "bad_vehicle_id",
                                        "too_many_vehicles")) <= fs.counters["received"] + \
        fs.counters["malformed"]


def test_top_renders_one_row_per_vehicle():
    fs = FleetStore(Clock())
    for vid in ("b", "a"):
        fs.liveliness(f"fsgw/{vid}/alive", True)
        fs.ingest(f"fsgw/{vid}/diag/cycle", cycle(7, "FAILSAFE", ("TRAJ_STALE",)))
    text = render(fs.snapshot(detail=False))
    rows = [ln.split() for ln in text.splitlines() if ln[:2] in ("a ", "b ")]
    assert [r[0] for r in rows] == ["a", "b"]
    assert rows[0][1:5] == ["alive", "FAILSAFE", "VERIFIED", "7"] and "TRAJ_STALE" in text


def test_a_restarted_gateway_is_a_new_run():
    clk = Clock()
    fs = FleetStore(clk)
    for i in range(20):
        fs.ingest("fsgw/v/diag/cycle", cycle(i, "FAILSAFE" if i >= 15 else "NOMINAL"))
    # the new process counts its cycles from 1 again on the same (system-wide) monotonic clock
    for i in range(1, 6):
        fs.ingest("fsgw/v/diag/cycle", cycle(i, "STANDSTILL", ("OBJECTS_STALE",), "NOT_VERIFIED", t=200 + 0.05 * i))
    v = fs.snapshot()["vehicles"][0]
    assert v["run"] == 2 and len(v["restarts"]) == 1 and v["restarts"][0]["after_t"] == cycle_t(19)
    assert len(v["series"]) == 5 and all(s[0] >= 200 for s in v["series"])    # the old run's cycles are gone
    assert [seg[2] for seg in v["timeline"]] == ["STANDSTILL"]
    assert v["interventions_total"] == 1                                      # totals carry on
    assert ("RESTART", "run 2") in [(e["fault"], e["event"]) for e in v["fault_events"]]
    # a clock going back at the same cycle count is a restart too
    fs.ingest("fsgw/v/diag/cycle", cycle(6, t=150.0))
    assert fs.snapshot()["vehicles"][0]["run"] == 3


def cycle_t(i: int) -> float:
    return json.loads(cycle(i))["t"]


def test_objects_are_validated_bounded_and_reset_by_a_restart():
    fs = FleetStore(Clock())
    fs.ingest("fsgw/v/diag/cycle", cycle(1))
    objs = [{"id": i, "class": "CAR", "x": 10.0 + i, "y": 0.0, "yaw": 0.1, "v": 5.0, "length": 4.5, "width": 1.9}
            for i in range(100)]
    assert fs.ingest("fsgw/v/diag/objects", json.dumps({"t": 100.0, "count": 100, "objects": objs}))
    kept = fs.snapshot()["vehicles"][0]["objects"]
    assert len(kept) == S.MAX_OBJECTS and kept[0] == [10.0, 0.0, 0.1, 4.5, 1.9, "CAR"]
    for bad in ({"objects": "x"}, {"objects": [{"x": 1, "y": 2}]},
                {"objects": [dict(objs[0], length=1e6)]}, {"objects": [dict(objs[0], x=float("nan"))]}):
        assert not fs.ingest("fsgw/v/diag/objects", json.dumps(bad))
    assert len(fs.snapshot()["vehicles"][0]["objects"]) == S.MAX_OBJECTS     # the bad ones changed nothing
    fs.ingest("fsgw/v/diag/cycle", cycle(0))                                  # restarted
    assert fs.snapshot()["vehicles"][0]["objects"] == []
