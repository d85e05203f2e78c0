"""Freshness by the sender's timestamps that no single frame or short burst can poison (gateway/freshness.py),
and through CAN: a forged timestamp jump is rejected, flagged, and the stream stays usable."""

import numpy as np
import pytest

from gateway.app import Fault
from gateway.freshness import CONFIRM_S, Freshness, SenderClock

from .harness import Loop, mode_names

MAX_DELAY = 0.1
PERIOD = 0.02                       # 50 Hz


def stream(clock, t0, t1, skew=0.0, delay=0.0, seed=0):
    """Frames every PERIOD from t0 to t1 (arrival times), sender time = arrival - 5 ms jitter - delay + skew."""
    rng = np.random.default_rng(seed)
    out = []
    for t in np.arange(t0, t1, PERIOD):
        arrival = t + delay
        out.append((arrival, clock.check(t + skew - 0.005 * rng.random(), arrival, MAX_DELAY)))
    return out


def unusable(verdicts):
    """Seconds from the first to the last frame not accepted."""
    bad = [t for t, v in verdicts if v not in (Freshness.FRESH, Freshness.RESYNC)]
    return (bad[-1] - bad[0]) if bad else 0.0


def test_a_steady_stream_is_fresh():
    c = SenderClock()
    assert {v for _, v in stream(c, 0.0, 20.0)} == {Freshness.FRESH}


@pytest.mark.parametrize("jump", [1000.0, -1000.0, 0.5, -0.5])
def test_one_forged_timestamp_is_rejected_and_changes_nothing(jump):
    c = SenderClock()
    stream(c, 0.0, 5.0)
    assert c.check(5.0 + jump, 5.001, MAX_DELAY) in (Freshness.JUMP, Freshness.LATE)
    after = stream(c, 5.02, 10.0, seed=1)
    assert {v for _, v in after} == {Freshness.FRESH} and c.jumps == 0


def test_a_burst_of_forged_timestamps_shorter_than_the_confirmation_changes_nothing():
    c = SenderClock()
    stream(c, 0.0, 5.0)
    forged = [c.check(t + 1000.0, t + 0.001, MAX_DELAY) for t in np.arange(5.0, 5.0 + CONFIRM_S - 0.05, 0.01)]
    assert set(forged) == {Freshness.JUMP}
    assert {v for _, v in stream(c, 5.5, 8.0, seed=2)} == {Freshness.FRESH}


@pytest.mark.parametrize("skew", [1000.0, -1000.0, 4294967.296])   # forward, backward, the 32-bit ms wrap
def test_a_sender_clock_that_jumps_is_followed_within_a_second_with_a_flag(skew):
    c = SenderClock()
    stream(c, 0.0, 5.0)
    after = stream(c, 5.0, 8.0, skew=skew if skew != 4294967.296 else -skew, seed=3)
    assert unusable(after) < 1.0
    assert [v for _, v in after].count(Freshness.RESYNC) == 1 and c.jumps == 1
    assert after[-1][1] is Freshness.FRESH


def test_a_stream_held_back_in_transit_stays_late():
    c = SenderClock()
    stream(c, 0.0, 5.0)
    held = stream(c, 5.0, 8.0, delay=0.3)               # stops for 0.3 s, then every frame 0.3 s late
    assert {v for _, v in held} == {Freshness.LATE} and c.jumps == 0
    assert {v for _, v in stream(c, 8.3, 10.0, seed=4)} == {Freshness.FRESH}


def test_a_sender_that_restarts_on_another_clock_is_followed():
    c = SenderClock()
    stream(c, 0.0, 5.0)
    back = stream(c, 8.0, 10.0, skew=-7.0)              # 3 s of silence, its clock from 0 again
    assert unusable(back) < 1.0 and c.jumps == 1


def test_a_forged_future_timestamp_through_can_blocks_nothing():
    lp = Loop()
    try:
        lp.warm()
        v = lp.vehicle
        ego = {"PosX": v.x, "PosY": v.y, "Yaw": v.yaw, "Speed": v.v, "LonAccel": 0.0, "YawRate": 0.0, "Curvature": 0.0}
        real = lp.sender.frame("EgoState", dict(ego, TimestampMs=lp.ms()))
        forged = lp.sender.frame("EgoState", dict(ego, TimestampMs=(lp.ms() + 1_000_000) & 0xFFFFFFFF))  # next counter
        lp.send_ego = False
        lp.cycle(inject=[real, forged])
        lp.send_ego = True
        assert lp.gw.stats.rejected["clock_jump"] == 1, (lp.gw.stats.rejected, lp.gw.inputs.rx["EgoState"].errors)
        assert "CLOCK_JUMP" in lp.gw.last_record.faults
        cmds = lp.run(20)                                # 1 s
        assert "EGO_STALE" not in lp.gw.last_record.faults
        assert mode_names(cmds)[-1] == "NOMINAL"
        assert lp.gw.inputs.rx["EgoState"].clock.jumps == 0
        assert int(Fault.CLOCK_JUMP) == 1024
    finally:
        lp.close()
