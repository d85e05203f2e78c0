"""A receive path a flood cannot stall: foreign frames are counted and dropped before decoding, a
lock-step cycle reads at most PRE_COMMAND_FRAMES frames before its command (the rest after it), and on
SocketCAN the bus is opened with kernel filters for the DBC's IDs. The timing is bench/flood_bench.py's."""

from __future__ import annotations

import can

from gateway import service
from gateway.app import PRE_COMMAND_FRAMES
from gateway.codec import Codec, receive_filters
from gateway.config import CanConfig, Config

from .harness import Loop, mode_names

FOREIGN = can.Message(arbitration_id=0x3A5, data=bytes(8), is_extended_id=False)
FLOOD = 10000


def test_a_flood_of_foreign_frames_neither_delays_the_command_nor_stops_the_loop():
    lp = Loop()
    attacker = can.Bus(interface="virtual", channel=lp.channel, receive_own_messages=False, ignore_config=True)
    read_before_command: list[int] = []
    send = lp.gw.tx.send
    cycle_start = [0]

    def watched(name, signals):
        if name == "GatewayCommand":
            read_before_command.append(lp.gw.stats.frames - cycle_start[0])
        return send(name, signals)

    try:
        lp.warm()
        lp.gw.tx.send = watched
        for _ in range(8):
            for _ in range(FLOOD):                      # queued before the cycle's own inputs
                attacker.send(FOREIGN)
            cycle_start[0] = lp.gw.stats.frames
            lp.cycle()
        flooded = mode_names(lp.commands[-8:])
        lp.gw.tx.send = send
        for _ in range(4):
            lp.cycle()
        assert lp.gw.stats.rejected["unknown_id"] == 8 * FLOOD
        assert len(read_before_command) == 8 and max(read_before_command) <= PRE_COMMAND_FRAMES
        assert set(flooded) == {"NOMINAL"}               # its inputs were read after the command, and used
        assert lp.gw.last_record.verdict == "VERIFIED" and mode_names(lp.commands)[-1] == "NOMINAL"
    finally:
        attacker.shutdown()
        lp.close()


def test_socketcan_is_opened_with_kernel_filters_for_the_dbc_ids(monkeypatch):
    seen = {}
    monkeypatch.setattr(service.can, "Bus", lambda **kw: seen.update(kw) or "bus")
    service.open_bus(Config(can=CanConfig(interface="socketcan", channel="can0")))
    ids = {f["can_id"] for f in seen["can_filters"]}
    assert ids == {m.frame_id for m in Codec().db.messages} and 0x3A5 not in ids
    assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in seen["can_filters"])
    seen.clear()
    service.open_bus(Config(can=CanConfig(interface="virtual", channel="x")))
    assert "can_filters" not in seen                   # software filters would end recv(0) at a foreign frame
    assert receive_filters(Codec())
