"""The receive contract every input stream keeps, as one mixin of tests run per stream (as opendbc's safety
tests share theirs per message): silence raises the stream's stale fault, nothing is adopted while it
holds and the command follows the trajectory verified last, and the stream recovers when it resumes; a frame
with a bad CRC or a wrong length is rejected, counted and flagged, and verification goes on."""

from __future__ import annotations

import contextlib
from typing import Callable

import can
import pytest

from .harness import Loop, car

SILENCE_CYCLES = 12          # 0.6 s: twice the longest input timeout (the trajectory's 0.3 s)
RECOVERY_CYCLES = 30


@contextlib.contextmanager
def tampered(lp: Loop, message: str, change: Callable[[can.Message], can.Message]):
    """The next frame of ``message`` the vehicle side sends, replaced by ``change(frame)`` (once); yields the
    list that holds the original once it was sent."""
    frame_id = lp.codec.by_name[message].frame_id
    real, done = lp.sender.send, []

    def send(msg: can.Message) -> None:
        if not done and msg.arbitration_id == frame_id:
            done.append(msg)
            msg = change(msg)
        real(msg)

    lp.sender.send = send
    try:
        yield done
    finally:
        lp.sender.send = real


def _bad_crc(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[0] ^= 0x5A                                      # the CRC byte (E2E profile: byte 0)
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_fd=msg.is_fd, is_extended_id=False)


def _short(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data[:8]), is_fd=msg.is_fd,
                       is_extended_id=False)


class InputStreamTests:
    """The tests of one input stream: ``MESSAGE`` (the frame tampered with), ``STALE`` (its stale fault),
    ``SENDING`` (the harness's switch of the stream), ``OBSTACLES`` (objects on the bus)."""

    MESSAGE: str
    STALE: str
    SENDING: str
    OBSTACLES: tuple = ()

    @pytest.fixture
    def lp(self):
        lp = Loop(obstacles=list(self.OBSTACLES))
        yield lp
        lp.close()

    def _cycles_until_tampered(self, lp: Loop, done: list) -> None:
        for _ in range(3):                               # the trajectory goes out every second cycle
            lp.cycle()
            if done:
                return
        pytest.fail(f"no {self.MESSAGE} frame was sent")

    def _recovers(self, lp: Loop) -> bool:
        for _ in range(RECOVERY_CYCLES):
            lp.cycle()
            rec = lp.gw.last_record
            if rec.adopted and rec.verdict == "VERIFIED" and self.STALE not in rec.faults:
                return True
        return False

    def test_silence_raises_the_stale_fault_and_keeps_the_last_verified(self, lp):
        lp.warm()
        setattr(lp, self.SENDING, False)
        kept, adopted_while_stale = None, 0
        for _ in range(SILENCE_CYCLES):
            lp.cycle()
            rec = lp.gw.last_record
            if self.STALE in rec.faults:
                kept = lp.gw.active if kept is None else kept
                adopted_while_stale += rec.adopted
                assert lp.gw.active is kept                  # the command follows the trajectory verified last
        assert kept is not None, f"{self.STALE} never raised in {SILENCE_CYCLES} silent cycles"
        assert adopted_while_stale == 0
        assert lp.commands[-1]["TrajId"] == kept.traj_id
        setattr(lp, self.SENDING, True)
        assert self._recovers(lp)

    @pytest.mark.parametrize("change, counted, flag", [(_bad_crc, "crc", "E2E_ERROR"), (_short, "dlc", None)],
                             ids=["bad CRC", "wrong length"])
    def test_a_broken_frame_is_rejected_counted_and_flagged(self, lp, change, counted, flag):
        lp.warm()
        before = lp.gw.stats.rejected[counted]
        with tampered(lp, self.MESSAGE, change) as done:
            self._cycles_until_tampered(lp, done)
        assert lp.gw.stats.rejected[counted] == before + 1
        assert flag is None or flag in lp.gw.last_record.faults
        assert self._recovers(lp)


class TestEgoState(InputStreamTests):
    MESSAGE, STALE, SENDING = "EgoState", "EGO_STALE", "send_ego"


class TestObjectList(InputStreamTests):
    MESSAGE, STALE, SENDING = "ObjectData", "OBJECTS_STALE", "send_objects"
    OBSTACLES = (car(120.0, 1.75, 8.0),)                  # far ahead in the other lane: one ObjectData frame


class TestIntendedTrajectory(InputStreamTests):
    MESSAGE, STALE, SENDING = "IntendedTrajPoint", "TRAJ_STALE", "send_traj"
