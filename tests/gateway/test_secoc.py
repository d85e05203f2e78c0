"""SecOC (gateway/secoc.py): frames forged without the key, replays with advanced counters and replayed
freshness syncs are rejected, counted (AUTH_ERROR) and change nothing: through CAN the gateway commands
exactly what it commands without the attack. The same forged object lists do change the commands of a
gateway without SecOC, so the attack is a real one. Freshness windows, resynchronisation and key files."""

from __future__ import annotations

import os

import can
import pytest

from gateway.codec import Codec
from gateway.config import ConfigError, parse_config
from gateway.resources import check_key_file, load_config, secoc_of
from gateway.secoc import (INPUT_NODES, SYNC_PERIOD_S, AuthFailure, KeyFileError, Keys, Node, SecOC, inputs_view,
                           load_keys, write_keys)

from .harness import Loop, front_x, mode_names, static

ATTACKER = Codec()                      # the DBC, the data IDs and the CRC: everything but the keys
OBSTACLE_AHEAD = 40.0                   # m from the ego's start to a stopped car in its lane
ATTACK = range(10, 60)                  # cycles under attack (the fail-safe reaction falls in it)
CYCLES = 100


def _loop(signed: bool = True, obstacle: bool = True) -> Loop:
    lp = Loop(accel=1.5 if obstacle else 0.0, signed=signed)
    lp.obstacles = [static(lp.vehicle.x + OBSTACLE_AHEAD, lp.vehicle.y)] if obstacle else []
    return lp


def _next(lp: Loop, name: str) -> int:
    """The counter after the one of the cycle's real frame (attack frames are built before it is sent)."""
    return (lp.sender.counters[name] + 1) % 16


def _empty_list(lp: Loop) -> can.Message:
    """A header after the cycle's real one with no object: next counter, later timestamp, valid CRC."""
    return ATTACKER.encode("ObjectListHeader", {"TimestampMs": lp.ms() + 5, "ListId": (lp.sender.list_id + 2) % 65536,
                                                "NumObjects": 0, "SensorRange": 1000.0}, _next(lp, "ObjectListHeader"))


def _ego_jump(lp: Loop) -> can.Message:
    v = lp.vehicle
    return ATTACKER.encode("EgoState", {"TimestampMs": lp.ms() + 5, "PosX": v.x - 30.0, "PosY": v.y, "Yaw": v.yaw,
                                        "Speed": 0.0}, _next(lp, "EgoState"))


def _run(lp: Loop, attack) -> list[dict]:
    """CYCLES cycles, ``attack(lp)`` -> frames injected after the real inputs in the ATTACK cycles."""
    records = []
    for k in range(CYCLES):
        lp.cycle(inject=attack(lp) if k in ATTACK else ())
        records.append(lp.gw.last_record)
    return records


def _commands(lp: Loop) -> list[tuple]:
    return [(c["Mode"], c["TrajId"], c["AccelRequest"], c["CurvatureRequest"]) for c in lp.commands]


def test_frames_forged_without_the_key_are_rejected_and_change_nothing():
    control, attacked, unsigned = _loop(), _loop(), _loop(signed=False)
    try:
        _run(control, lambda lp: [])
        recs = _run(attacked, lambda lp: [_empty_list(lp), _ego_jump(lp)])
        _run(unsigned, lambda lp: [_empty_list(lp)])
        assert attacked.gw.stats.rejected["auth"] == 2 * len(ATTACK)
        assert _commands(attacked) == _commands(control)         # nothing of the attack got in
        assert all("AUTH_ERROR" in r.faults for r in recs[ATTACK.start:ATTACK.stop])
        recovered = [k for k in range(ATTACK.stop, CYCLES) if "AUTH_ERROR" not in recs[k].faults]
        assert recovered and (recovered[0] - ATTACK.stop) * attacked.cfg.period_s <= 1.05
        assert "FAILSAFE" in mode_names(control.commands)
        assert front_x(control) < control.obstacles[0]["PosX"] - 2.0  # stopped short of the car (its rear)
        # the same forged lists blind a gateway without SecOC: it drives on towards the car it no longer sees
        assert _commands(unsigned) != _commands(control)
        assert front_x(unsigned) > front_x(control) + 1.0
    finally:
        for lp in (control, attacked, unsigned):
            lp.close()


def _sniffer(lp: Loop) -> can.BusABC:
    return can.Bus(interface="virtual", channel=lp.channel, receive_own_messages=False, ignore_config=True)


def _with_counter(msg: can.Message, counter: int) -> can.Message:
    """A recorded frame with its E2E counter advanced and its CRC recomputed (what needs no key)."""
    from gateway.e2e import profile2_crc

    data = bytearray(msg.data)
    data[1] = (data[1] & 0xF0) | (counter & 0xF)
    name = ATTACKER.by_id[msg.arbitration_id].name
    data[0] = profile2_crc(data, ATTACKER.data_id[name])
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_fd=True, is_extended_id=False)


def test_replays_with_advanced_counters_and_replayed_syncs_are_rejected():
    control, attacked = _loop(obstacle=False), _loop(obstacle=False)
    sniff = _sniffer(attacked)
    recorded: dict[str, list] = {"EgoState": [], "FreshnessSync": []}
    try:
        _run(control, lambda lp: [])

        def replay(lp):
            while (m := sniff.recv(timeout=0.0)) is not None:
                name = ATTACKER.by_id[m.arbitration_id].name if m.arbitration_id in ATTACKER.by_id else ""
                if name in recorded:
                    recorded[name].append(m)
            old = recorded["EgoState"][len(recorded["EgoState"]) // 2]     # from up to 1 s earlier
            return [_with_counter(old, _next(lp, "EgoState")), recorded["FreshnessSync"][0]]

        recs = _run(attacked, replay)
        assert attacked.gw.stats.rejected["auth"] == 2 * len(ATTACK)
        assert _commands(attacked) == _commands(control)
        assert all("AUTH_ERROR" in r.faults for r in recs[ATTACK.start:ATTACK.stop])
        assert set(mode_names(attacked.commands)[5:]) == {"NOMINAL"}          # throughout, and after it
    finally:
        sniff.shutdown()
        control.close()
        attacked.close()


def test_a_restarted_sender_is_taken_at_its_first_sync():
    lp = Loop()
    try:
        lp.warm()
        keys = Keys.for_simulation()
        later = max(lp.codec.secoc.tx_fv.values()) + 10 ** 6          # its wall clock, a second later
        lp.sender.codec = Codec(secoc=inputs_view(keys, later))
        lp.sender._last_sync.clear()
        lp.codec = Codec(secoc=lp.sender.codec.secoc)                   # the vehicle keeps the gateway's value
        lp.codec.secoc.rx_fv.update(lp.gw.codec.secoc.tx_fv)
        lp.codec.secoc.rx_fv[Node.FSGW] = lp.gw.codec.secoc.tx_fv[Node.FSGW] - 1
        for _ in range(5):
            lp.cycle()
        assert lp.gw.stats.rejected["auth"] == 0 and mode_names(lp.commands)[-1] == "NOMINAL"
    finally:
        lp.close()


def _pair(start: int = 10 ** 15) -> tuple[SecOC, SecOC]:
    keys = Keys.generate()
    return (SecOC(keys=keys, tx_nodes=INPUT_NODES, rx_nodes=frozenset(), fv_start=start),
            SecOC(keys=keys, tx_nodes=frozenset(), rx_nodes=INPUT_NODES, fv_start=0))


def _codecs(start: int = 10 ** 15) -> tuple[Codec, Codec]:
    tx, rx = _pair(start)
    return Codec(secoc=tx), Codec(secoc=rx)


def _ego(codec: Codec, k: int) -> can.Message:
    return codec.encode("EgoState", {"TimestampMs": k, "Speed": 1.0}, k % 16)


def test_the_receiver_follows_lost_frames_up_to_its_window_and_resyncs_at_the_next_sync():
    tx, rx = _codecs()
    rx.decode(tx.encode_sync(Node.VEHICLE, 0), 0.0)
    for k in range(3):
        rx.decode(_ego(tx, k), 0.0)
    for k in range(500):                                # lost on the way
        _ego(tx, k)
    rx.decode(_ego(tx, 1), 0.0)                          # 501 frames ahead: within the window
    for k in range(600):
        _ego(tx, k)
    with pytest.raises(Exception, match="MAC does not verify"):
        rx.decode(_ego(tx, 2), 0.0)
    rx.decode(tx.encode_sync(Node.VEHICLE, 1), 0.0)      # the sender's next sync
    assert rx.decode(_ego(tx, 3), 0.0).name == "EgoState"


def test_the_trailer_covers_every_signal_and_the_counter_but_a_replay_fails():
    tx, rx = _codecs()
    rx.decode(tx.encode_sync(Node.PLANNER, 0), 0.0)
    m = tx.encode("IntendedTrajHeader", {"TimestampMs": 5, "TrajId": 1, "NumPoints": 2, "DtMs": 100}, 1)
    for byte in range(1, len(m.data)):                  # any changed byte (CRC recomputed) fails
        bad = bytearray(m.data)
        bad[byte] ^= 0x01
        forged = ATTACKER.seal("IntendedTrajHeader", bad)
        with pytest.raises(Exception, match="MAC does not verify|range"):
            rx.decode(forged, 0.0)
    assert rx.decode(m, 0.0).signals["TrajId"] == 1
    with pytest.raises(Exception, match="MAC does not verify"):
        rx.decode(m, 0.0)                               # the same frame again


def test_sync_replays_and_frames_before_any_sync_are_rejected():
    tx, rx = _pair()
    payload = bytearray(16)
    assert rx.verify(Node.VEHICLE, 0x11, payload) is AuthFailure.NO_SYNC
    a, b = Codec(secoc=tx), Codec(secoc=rx)
    first = a.encode_sync(Node.VEHICLE, 0)
    b.decode(first, 0.0)
    a.encode("EgoState", {"TimestampMs": 1}, 0)
    b.decode(a.encode_sync(Node.VEHICLE, 1), 0.0)
    with pytest.raises(Exception, match="not ahead"):
        b.decode(first, 0.0)


def test_key_files_readable_by_others_or_malformed_are_refused(tmp_path):
    path = tmp_path / "secoc.keys"
    write_keys(path, Keys.generate())
    assert (os.stat(path).st_mode & 0o777) == 0o600
    assert set(load_keys(path).by_node) == set(Node)
    cfg = parse_config({"secoc": {"enabled": True, "key_file": str(path)}})
    assert secoc_of(cfg.secoc) is not None
    os.chmod(path, 0o640)
    with pytest.raises(KeyFileError, match="group or others"):
        load_keys(path)
    with pytest.raises(ConfigError, match="secoc.key_file"):
        check_key_file(cfg.secoc)
    toml = tmp_path / "fsgw.toml"
    toml.write_text(f'[secoc]\nenabled = true\nkey_file = "{path}"\n')
    with pytest.raises(ConfigError, match="secoc.key_file"):
        load_config(toml)
    os.chmod(path, 0o600)
    if os.geteuid() == 0:                            # only root can give the file to another user (CI is root)
        os.chown(path, 12345, -1)
        with pytest.raises(KeyFileError, match="belongs to uid 12345"):
            load_keys(path)
        os.chown(path, 0, -1)
    path.write_text('VEHICLE = "00"\n')
    os.chmod(path, 0o600)
    with pytest.raises(KeyFileError, match="VEHICLE"):
        load_keys(path)
    with pytest.raises(ConfigError, match="required"):
        parse_config({"secoc": {"enabled": True}})
    assert SYNC_PERIOD_S <= 1.0
