"""The real Gateway on python-can's virtual bus, in-process, closed loop in lock-step."""

import time

import can
import pytest

from gateway.app import Fault, Gateway
from gateway.command import sample_command
from gateway.config import BudgetMode, Config, ZenohConfig

from .harness import Loop, front_x, mode_names, static


@pytest.fixture
def loop():
    lp = Loop()
    yield lp
    lp.close()


def test_valid_stream_gives_nominal_commands_following_the_intended_trajectory():
    lp = Loop(accel=1.0)
    try:
        cmds = lp.run(30)
        modes = mode_names(cmds)
        i0 = modes.index("NOMINAL")           # the first verification may take a few lock-step cycles
        assert i0 <= 10 and modes[i0:] == ["NOMINAL"] * (30 - i0)
        rec = lp.gw.last_record
        # no input fault; a DEADLINE_MISS (held 1 s) is the host's speed, seen in CI next to the VM tests
        assert rec.verdict == "VERIFIED" and set(rec.faults) <= {"DEADLINE_MISS"}
        # the command follows the intended trajectory: acceleration ~1 m/s^2 (feed-forward + speed feedback)
        assert all(abs(c["AccelRequest"] - 1.0) < 0.5 for c in cmds[i0 + 4:])    # 4 cycles to settle
        # before the first verified trajectory is executed the moving vehicle is braked (STANDSTILL, the
        # base case); from then on it follows the planner's 1 m/s^2
        braked = sum(1 for m in modes[:i0])
        assert modes[0] == "STANDSTILL"
        assert lp.vehicle.v == pytest.approx(8.0 - 8.0 * braked * 0.05 + 1.0 * (30 - braked) * 0.05, abs=0.5)
        assert abs(lp.vehicle.y) < 0.2
        # verified trajectories were announced with consistent frames
        heads = [o for o in lp.outputs if o.name == "VerifiedTrajHeader"]
        pts = [o for o in lp.outputs if o.name == "VerifiedTrajPoint"]
        assert heads and len(pts) == sum(int(h.signals["NumPoints"]) for h in heads)
        status = [o for o in lp.outputs if o.name == "GatewayStatus"]
        assert 10 <= len(status) <= 20                  # 10 Hz over 1.5 s
        assert status[-1].signals["State"] in ((1, 2) if rec.faults else (1,))  # RUNNING (DEGRADED on a miss)
    finally:
        lp.close()


def test_dangerous_intended_trajectory_yields_failsafe_and_no_collision():
    lp = Loop(accel=2.0, obstacles=[static(90.0, 0.0)], map_name="urban_crossing", lane="east_in", s0=20.0,
              v0=6.0)
    try:
        lp.obstacles = [static(70.0, -1.75)]            # a static obstacle in the single east-bound lane
        cmds = lp.run(180)
        modes = mode_names(cmds)
        assert "FAILSAFE" in modes
        assert lp.gw.stats.interventions >= 1
        assert modes[-1] == "STANDSTILL" and lp.vehicle.v < 0.05
        # independent: the executed motion stops before the obstacle's rear (70 - 2)
        assert front_x(lp) < 68.0
        assert abs(lp.vehicle.y + 1.75) < 0.3
    finally:
        lp.close()


def _frame(lp, name, signals, counter=None):
    c = lp.sender.counters[name] if counter is None else counter
    return lp.codec.encode(name, signals, c)


def _ego_signals(lp, dx=0.0):
    v = lp.vehicle
    return {"TimestampMs": lp.ms() + 1, "PosX": v.x + dx, "PosY": v.y, "Yaw": v.yaw, "Speed": v.v, "LonAccel": 0.0,
            "YawRate": 0.0, "Curvature": 0.0}


def test_wrong_crc_is_rejected(loop):
    loop.warm()
    f = _frame(loop, "EgoState", _ego_signals(loop, dx=50.0))
    f.data[0] ^= 0x5A
    loop.cycle(inject=[f])
    assert loop.gw.stats.rejected["crc"] == 1
    assert "E2E_ERROR" in loop.gw.last_record.faults
    assert abs(loop.gw.inputs.ego.signals["PosX"] - loop.vehicle.x) < 5.0      # the corrupted one was not used


def test_counter_jump_and_repeat_are_rejected(loop):
    loop.warm()
    sent = loop.sender
    loop.send_ego = False
    c = sent.counters["EgoState"]
    good = sent.frame("EgoState", _ego_signals(loop))
    repeat = _frame(loop, "EgoState", _ego_signals(loop), counter=c)      # authentic, its counter repeated
    jump = _frame(loop, "EgoState", dict(_ego_signals(loop, dx=30.0), TimestampMs=loop.ms() + 2),
                  counter=(c + 6) % 16)
    loop.cycle(inject=[good, repeat, jump])                   # a repeat and a jump of 6
    r = loop.gw.inputs.rx["EgoState"].errors
    assert r["counter_repeat"] == 1 and r["counter_jump"] == 1
    assert loop.gw.stats.rejected["counter"] == 2
    assert "E2E_ERROR" in loop.gw.last_record.faults
    assert abs(loop.gw.inputs.ego.signals["PosX"] - loop.vehicle.x) < 5.0


def test_repeated_counter_errors_invalidate_until_recovery(loop):
    active = loop.warm()
    loop.send_ego = False
    c = loop.sender.counters["EgoState"]
    cmds = [loop.cycle(inject=[_frame(loop, "EgoState", _ego_signals(loop), counter=c) for _ in range(4)])
            for _ in range(2)]                                 # counter repeats: the score saturates
    assert loop.gw.inputs.rx["EgoState"].invalid
    assert "EGO_STALE" in loop.gw.last_record.faults
    assert loop.gw.active is active or loop.gw.active.adopted_at <= active.adopted_at + 0.2
    loop.send_ego = True
    for _ in range(6):
        loop.cycle()
    assert not loop.gw.inputs.rx["EgoState"].invalid and loop.gw.last_record.verdict == "VERIFIED"
    del cmds


def test_wrong_dlc_and_unknown_id_are_rejected(loop):
    loop.warm()
    f = _frame(loop, "EgoState", _ego_signals(loop))
    short = can.Message(arbitration_id=f.arbitration_id, data=bytes(f.data[:20]), is_fd=True, is_extended_id=False)
    unknown = can.Message(arbitration_id=0x3A5, data=bytes(8), is_extended_id=False)
    loop.cycle(inject=[short, unknown])
    assert loop.gw.stats.rejected["dlc"] == 1 and loop.gw.stats.rejected["unknown_id"] == 1
    assert loop.gw.last_record.verdict == "VERIFIED"           # the valid stream goes on


def test_out_of_range_value_is_rejected(loop):
    loop.warm()
    loop.send_ego = False                  # the forged frame is the sender's next one (its freshness value)
    m = loop.codec.by_name["EgoState"]
    sig = _ego_signals(loop)
    sig.update(Counter=loop.sender.counters["EgoState"], CRC=0, SecOCFreshness=0, SecOCMAC=0,
               Speed=300.0)                                            # raw fits 16 bits, DBC max 100
    f = loop.codec.seal("EgoState", bytearray(m.encode(sig, strict=False, padding=True)))   # signed, as its sender
    loop.cycle(inject=[f])
    assert loop.gw.stats.rejected["range"] == 1, loop.gw.stats.rejected
    assert "RANGE_ERROR" in loop.gw.last_record.faults
    assert loop.gw.inputs.ego.signals["Speed"] < 100


def test_incomplete_object_list_and_mismatched_ids_are_rejected(loop):
    loop.warm()
    loop.send_objects = False
    s = loop.sender
    s.list_id += 1
    hdr = s.frame("ObjectListHeader", {"TimestampMs": loop.ms() + 3, "ListId": s.list_id, "NumObjects": 2})
    one = s.frame("ObjectData", dict(static(200.0, 0.0), ListId=s.list_id, ObjIndex=0))
    before = loop.gw.inputs.objects
    loop.cycle(inject=[hdr, one])
    loop.cycle()                                                        # expires after one period
    assert loop.gw.inputs.objects_asm.errors["incomplete"] >= 1
    assert loop.gw.inputs.objects is before                                    # never used
    # a trajectory whose points carry another TrajId
    loop.send_traj = False
    s.traj_id += 1
    th = s.frame("IntendedTrajHeader", {"TimestampMs": loop.ms() + 4, "TrajId": s.traj_id, "NumPoints": 2,
                                        "DtMs": 100})
    pt = s.frame("IntendedTrajPoint", {"TrajId": s.traj_id + 1, "PointIndex": 0, "PosX": 1.0, "PosY": 0.0})
    before_t = loop.gw.inputs.intended
    loop.cycle(inject=[th, pt])
    assert loop.gw.inputs.traj_asm.errors["id_mismatch"] == 1
    assert loop.gw.inputs.intended is before_t


@pytest.mark.parametrize("stream, flag", [("send_ego", "EGO_STALE"), ("send_traj", "TRAJ_STALE"),
                                          ("send_objects", "OBJECTS_STALE")])
def test_stale_inputs_continue_the_last_verified_trajectory(stream, flag):
    lp = Loop(accel=0.5)
    try:
        active = lp.warm()
        setattr(lp, stream, False)
        seen = []
        for _ in range(115):                       # past the end of the verified intended part (5 s)
            c = lp.cycle()
            seen.append((c, lp.t - lp.cfg.period_s))
        assert flag in lp.gw.last_record.faults
        assert lp.gw.last_record.verdict == "NOT_VERIFIED"
        # nothing new adopted after the stream stopped (allow the first timeout window)
        assert lp.gw.active.adopted_at <= active.adopted_at + 0.35
        last = lp.gw.active
        for c, t in seen[-20:]:
            exp = sample_command(last, t, None, lp.cfg.command_law())
            assert int(c["Mode"]) == int(exp.mode)
        # the intended part ran out: the vehicle executes the fail-safe part (or has stopped)
        assert mode_names([seen[-1][0]])[0] in ("FAILSAFE", "STANDSTILL")
        assert "FAILSAFE" in mode_names([c for c, _ in seen])
    finally:
        lp.close()


def test_before_anything_is_verified_mode_is_standstill():
    lp = Loop(send_traj=False)
    try:
        cmds = lp.run(5)
        assert mode_names(cmds) == ["STANDSTILL"] * 5
        assert all(c["AccelRequest"] < 0 for c in cmds)
    finally:
        lp.close()


def test_deadline_miss_still_sends_on_time():
    lp = Loop(config=Config(zenoh=ZenohConfig(enabled=False), budget_mode=BudgetMode.WALL_CLOCK))
    try:
        lp.warm()
        real = lp.gw.verifier.verify

        hang = 0.25                                # far past the 30 ms budget (and any CI host's hiccup)

        def slow(*a, **k):
            time.sleep(hang)
            return real(*a, **k)

        lp.gw.verifier.verify = slow
        durations, sent_before = [], len(lp.commands)
        late_before = len(lp.gw.worker.late)              # the warm-up's own first verification may have run late
        for _ in range(20):                        # paced in real time, as the service runs
            t = time.perf_counter()
            lp.cycle()
            durations.append(time.perf_counter() - t)
            time.sleep(max(0.0, lp.cfg.period_s - (time.perf_counter() - t)))
        assert lp.gw.stats.deadline_misses >= 3
        assert "DEADLINE_MISS" in lp.gw.last_record.faults
        # the cycle gave up on the verifier instead of waiting for it (how close to the budget it returns is
        # a timing figure, measured by bench/gateway_bench.py, not asserted on a shared CI host)
        assert max(durations) < hang
        assert len(lp.commands) == sent_before + 20         # and every cycle sent its command
        # each discarded late result is kept with its wall time and the CPU time its thread got: a
        # verifier that sleeps gets (almost) none
        assert len(lp.gw.worker.late) > late_before
        for lv in list(lp.gw.worker.late)[late_before:]:
            assert lv.wall_ms >= 1e3 * hang and lv.thread_cpu_ms < lv.wall_ms - 50, lv
    finally:
        lp.close()


def test_tx_conflict_stops_commands():
    lp = Loop()
    try:
        lp.warm()
        foreign = lp.codec.encode("GatewayCommand", {"TimestampMs": 1, "Mode": 1, "TrajId": 1,
                                                      "AccelRequest": 3.0, "CurvatureRequest": 0.0}, 0)
        lp.sim_bus.send(foreign)
        lp.gw.step(lp.t)
        outs = [o.name for o in __import__("hil_sim.frames", fromlist=["x"]).read_outputs(lp.sim_bus, lp.codec)]
        assert "GatewayCommand" not in outs
        assert Fault.TX_CONFLICT in lp.gw.faults(lp.t)
        with pytest.raises(ValueError, match="whitelist"):
            lp.gw.tx.send("EgoState", {})
    finally:
        lp.close()


def test_error_frames_raise_bus_error(loop):
    loop.warm()
    loop.cycle(inject=[can.Message(is_error_frame=True, arbitration_id=0x20000080, data=bytes(8))])
    assert "BUS_ERROR" in loop.gw.last_record.faults


def test_gateway_runs_on_a_given_bus_in_real_time():
    """The documented entry point: Gateway(bus, config).run(stop) on its own thread. A command gap of a
    cycle or more passes only where a stall probe (a process that sleeps 1 ms at a time) saw the whole
    machine stand still: CI failed on a 127 ms gap here."""
    import threading

    from bench.stall_probe import StallProbe, overlaps

    probe_proc = StallProbe().start()
    ch = "fsgw-rt"
    gw_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    probe = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    gw = Gateway(gw_bus, Config(zenoh=ZenohConfig(enabled=False)))
    stop = threading.Event()
    th = threading.Thread(target=gw.run, args=(stop,), daemon=True)
    th.start()
    t0 = time.monotonic()
    got = []
    while time.monotonic() - t0 < 0.6:
        m = probe.recv(timeout=0.1)
        if m is not None and m.arbitration_id == 0x200:
            got.append(time.monotonic())
    stop.set()
    th.join(2)
    gw.close()
    gw_bus.shutdown()
    probe.shutdown()
    t_end = time.monotonic()
    stalls = probe_proc.stop()
    stalled = sum(d for s0, d in stalls if t0 <= s0 <= t_end)
    assert 8 - stalled / 0.05 <= len(got) <= 14      # 20 Hz over 0.6 s (fewer only for a stalled machine)
    late = [(a, b) for a, b in zip(got, got[1:]) if b - a >= 0.1]
    assert all(overlaps(stalls, late)), (late, stalls)


class DeadBus(can.BusABC):
    """An interface that is gone: ENODEV on receive, ENXIO on send."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)

    def _recv_internal(self, timeout):
        import errno

        raise can.CanOperationError("interface gone", error_code=errno.ENODEV)

    def send(self, msg, timeout=None):
        import errno

        raise can.CanOperationError("no such device", error_code=errno.ENXIO)


def reopening_factory(ch: str):
    """A bus factory on virtual channel ``ch`` and the list of the buses it opened."""
    opened = []

    def factory():
        b = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
        opened.append(b)
        return b

    return factory, opened


def test_bus_gone_is_reopened():
    """A dead interface (ENODEV on recv) raises BUS_ERROR and the gateway reopens its bus."""
    ch = "fsgw-reopen"
    factory, opened = reopening_factory(ch)
    probe = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    gw = Gateway(DeadBus(ch), Config(zenoh=ZenohConfig(enabled=False)), bus_factory=factory, clock=lambda: 5.0)
    try:
        gw.step(5.0)
        assert Fault.BUS_ERROR in gw.faults(5.0) and len(opened) == 1
        gw.step(5.05)
        m = probe.recv(1.0)
        while m is not None and m.arbitration_id != 0x200:
            m = probe.recv(0.2)
        assert m is not None                               # commands flow again on the reopened bus
        assert Fault.BUS_ERROR not in gw.faults(5.05 + 1.1)
    finally:
        gw.close()
        for b in opened + [probe]:
            b.shutdown()


def test_a_vehicle_far_off_its_verified_trajectory_brakes_without_feedback():
    """A localisation jump or a vehicle that does not follow: no feedback towards a trajectory that no
    longer describes it (which could swerve); brake along the verified curvature instead."""
    import numpy as np

    from gateway.command import ActiveTrajectory, Mode, sample_command
    from verifier import Trajectory

    n = 51
    tr = Trajectory(0.0, 0.1, np.linspace(0, 50, n), np.zeros(n), np.zeros(n), np.full(n, 10.0), np.zeros(n),
                    np.full(n, 0.01))
    act = ActiveTrajectory(tr, 30, 7, 0.0)
    near = sample_command(act, 1.0, (10.2, 0.3, 0.02, 10.0))
    assert near.mode == Mode.NOMINAL and abs(near.accel) < 2.0
    for ego in ((10.0, 3.0, 0.0, 10.0), (40.0, 0.0, 0.0, 10.0), (10.0, 0.0, 1.0, 10.0)):
        c = sample_command(act, 1.0, ego)
        assert c.mode == Mode.FAILSAFE and c.accel == -8.0 and abs(c.curvature - 0.01) < 1e-9, (ego, c)
    assert sample_command(act, 1.0, (10.0, 3.0, 0.0, 0.0)).mode == Mode.STANDSTILL


def test_receiver_thread_decodes_frames_as_they_arrive_in_order():
    """start_receiver(): frames are checked and assembled on arrival, without a cycle, and in order (a
    steady stream with rolling counters gives no counter or E2E rejection); a cycle then does not read
    the bus itself."""
    lp = Loop()
    try:
        sent = [0]
        send = lp.sim_bus.send

        def counting_send(msg, timeout=None):
            sent[0] += 1
            send(msg, timeout)

        lp.sim_bus.send = counting_send
        lp.gw.start_receiver()
        for _ in range(40):                          # 40 bursts of inputs, no cycle in between
            lp.send_inputs()
            deadline = time.monotonic() + 5.0        # the test's clock advances once the burst is in
            while time.monotonic() < deadline and lp.gw.stats.frames < sent[0]:
                time.sleep(0.002)
            lp.t += 0.05
        with lp.gw.lock:
            inputs = lp.gw.inputs
            assert inputs.ego is not None and inputs.objects is not None and inputs.intended is not None
            frames = lp.gw.stats.frames
            assert frames >= 40 * 3
            assert not lp.gw.stats.rejected, dict(lp.gw.stats.rejected)
        lp.gw.step(lp.t)
        assert lp.gw.stats.frames == frames          # the cycle did not drain the bus
    finally:
        lp.close()


def test_receiver_thread_reopens_a_dead_interface():
    ch = "fsgw-reopen-rx"
    factory, opened = reopening_factory(ch)
    gw = Gateway(DeadBus(ch), Config(zenoh=ZenohConfig(enabled=False)), bus_factory=factory)
    try:
        gw.start_receiver()
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not opened:
            time.sleep(0.01)
        assert len(opened) == 1
        assert Fault.BUS_ERROR in gw.faults(time.monotonic())
        assert gw.link.bus is opened[0] and gw.tx.bus is opened[0]
    finally:
        gw.close()
        for b in opened:
            b.shutdown()


def test_cycles_collect_garbage_after_their_work_when_the_automatic_gc_is_off(monkeypatch):
    """realtime_tuning turns the automatic collector off; each cycle then collects after its command and
    frames: young generation every cycle, middle every 10th, full every GC_FULL_EVERY-th."""
    import gc

    import gateway.runtime as runtime

    calls = []
    was_on = gc.isenabled()
    gc.enable()                                             # a known state, whatever ran before
    monkeypatch.setattr(runtime, "GC_FULL_EVERY", 20)
    monkeypatch.setattr(runtime.gc, "collect", lambda generation=2: calls.append(generation) or 0)
    lp = Loop()
    try:
        lp.run(3)
        assert calls == []                                  # automatic GC on: cycles leave it alone
        gc.disable()
        try:
            start = lp.gw.stats.cycles
            lp.run(40)
        finally:
            gc.enable()
        gens = dict(zip(range(start + 1, start + 41), calls))
        assert len(calls) == 40
        assert all(g == (2 if n % 20 == 0 else 1 if n % 10 == 0 else 0) for n, g in gens.items())
        assert calls.count(2) == 2
    finally:
        lp.close()
        if not was_on:
            gc.disable()


def test_diagnostics_get_the_verified_scenes_objects_at_10_hz():
    from gateway.diagnostics import objects_payload

    from .harness import car

    lp = Loop(obstacles=[static(90.0, -1.75, obj_id=7), car(60.0, 1.75, 9.0, obj_id=8)])
    sent: list = []
    lp.gw.diag = lambda kind, payload: sent.append((kind, payload))
    try:
        lp.run(40)                                         # 2 s at 20 Hz
        scenes = [p for k, p in sent if k == "objects"]
        assert 19 <= len(scenes) <= 21                     # every other cycle: 10 Hz
        doc = objects_payload(scenes[-1])
        assert doc["count"] == 2
        by_id = {o["id"]: o for o in doc["objects"]}
        assert by_id[7]["class"] == "STATIC" and abs(by_id[7]["x"] - 90.0) < 0.05 and abs(by_id[7]["y"] + 1.75) < 0.05
        assert by_id[8]["class"] == "CAR" and by_id[8]["length"] == pytest.approx(4.5, abs=0.05)
        assert abs(by_id[8]["x"] - 60.0) < 9.0 * 0.2        # as sent (the harness repeats its list), within latency
    finally:
        lp.close()
