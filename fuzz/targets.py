"""The fuzz targets, shared by the atheris harnesses (fuzz/run.py) and the tests.

Each target takes raw bytes and must either accept the input with every invariant holding, or reject it
with the module's own error type. Anything else (another exception, an invariant broken) is a finding.
"""

from __future__ import annotations

import atexit
import json
import math
import struct
import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import can
from cantools.autosar import compute_profile2_crc

from gateway.codec import Codec, DecodeError
from gateway.config import ConfigError, parse_config
from verifier.errors import RoadMapError
from verifier.road import parse_road_map, sample_map_path

_codec: Codec | None = None
_gw = None
_t = [1000.0]
_IDS: list[int] = []


def codec() -> Codec:
    global _codec, _IDS
    if _codec is None:
        _codec = Codec()
        _IDS = sorted(_codec.by_id)
    return _codec


def gateway():
    """One gateway (virtual bus) whose receive path the frames go through."""
    global _gw
    if _gw is None:
        from gateway.app import Gateway
        from gateway.config import Config, ZenohConfig

        bus = can.Bus(interface="virtual", channel="fsgw-fuzz", receive_own_messages=False, ignore_config=True)
        _gw = Gateway(bus, Config(zenoh=ZenohConfig(enabled=False)), codec=codec(), clock=lambda: _t[0])
        # it lives as long as the process: close it (and its bus) at exit, not in the garbage collector
        atexit.register(bus.shutdown)
        atexit.register(_gw.close)
    return _gw


def frame_from_bytes(data: bytes) -> can.Message:
    """Structure from the first bytes: flags, ID (a known one or any 11/29-bit), length, optional valid CRC."""
    c = codec()
    if len(data) < 4:
        data = data + bytes(4 - len(data))
    flags, pick, ident = data[0], data[1], struct.unpack_from("<H", data, 2)[0]
    payload = bytearray(data[4:4 + 64])
    if flags & 1:
        fid = _IDS[pick % len(_IDS)]
    else:
        fid = ident & (0x1FFFFFFF if flags & 8 else 0x7FF)
    m = c.by_id.get(fid)
    if flags & 2 and m is not None:                      # exact length: go past the DLC check
        payload = (payload + bytes(m.length))[:m.length]
    if flags & 4 and m is not None and payload:          # a valid CRC: go past the E2E check
        crc = compute_profile2_crc(bytes(payload), c.data_id[m.name])
        if crc is not None:                              # None: too short for profile 2
            payload[0] = crc
    return can.Message(arbitration_id=fid, data=bytes(payload), is_extended_id=bool(flags & 8), is_fd=True,
                       is_error_frame=bool(flags & 16 and flags & 32), is_remote_frame=bool(flags & 64 and
                                                                                       flags & 128))


def check_frame(data: bytes) -> bool:
    """Decode one frame; if accepted, it must really be valid (independent re-check). Then feed it to the
    gateway's receive path, which must never raise. True if the frame was accepted by the decoder."""
    c = codec()
    msg = frame_from_bytes(data)
    accepted = False
    try:
        d = c.decode(msg, _t[0])
        accepted = True
    except DecodeError:
        pass
    if accepted:
        m = c.by_id[msg.arbitration_id]
        assert not msg.is_extended_id and not msg.is_error_frame and not msg.is_remote_frame
        assert len(msg.data) == m.length
        assert msg.data[0] == compute_profile2_crc(bytes(msg.data), c.data_id[m.name])
        for s in m.signals:
            v = d.signals[s.name]
            assert math.isfinite(v)
            assert s.minimum is None or v >= s.minimum - 1e-9, (s.name, v)
            assert s.maximum is None or v <= s.maximum + 1e-9, (s.name, v)
    gw = gateway()
    gw.inputs.on_frame(msg, _t[0])
    _t[0] += 0.001
    if int(_t[0] * 1000) % 50 == 0:
        gw.snapshot(_t[0])                               # assembled data -> a verifier Scene, or a reason
    return accepted


def _document(data: bytes, example, parse, errors):
    """A leading 0 byte: the rest mutates ``example()``; otherwise the bytes are text for ``parse``.
    None when the text does not even parse (the loaders are not reached)."""
    if data[:1] == b"\x00":
        return _mutated(example(), data[1:])
    try:
        return parse(data.decode("utf-8", errors="replace"))
    except errors:
        return None


def check_config(data: bytes) -> None:
    """TOML text (or a mutation of the example config): a Config or ConfigError, nothing else."""
    doc = _document(data, _example_config, tomllib.loads, tomllib.TOMLDecodeError)
    if doc is None:
        return
    try:
        cfg = parse_config(doc)
    except ConfigError:
        return
    assert 0 < cfg.budget_s < cfg.period_s
    assert cfg.vehicle_id and all(ch.isalnum() or ch in "-_" for ch in cfg.vehicle_id)
    from gateway.config import is_loopback_endpoint

    assert cfg.zenoh.allow_remote or all(is_loopback_endpoint(e) for e in cfg.zenoh.listen)


def check_map(data: bytes) -> None:
    """JSON text (or a mutation of a sample map): a RoadMap or RoadMapError, nothing else."""
    doc = _document(data, _example_map, json.loads, (json.JSONDecodeError, RecursionError))
    if doc is None:
        return
    try:
        road = parse_road_map(doc, "<fuzz>")
    except RoadMapError:
        return
    for lane in road.lanes.values():
        assert lane.width > 0 and math.isfinite(lane.length) and lane.length > 0
        for nb in (lane.left, lane.right):
            assert nb is None or nb in road.lanes
        for succ in lane.successors:
            assert succ in road.lanes


_cfg_doc = None
_map_doc = None


def _example_config() -> dict:
    global _cfg_doc
    if _cfg_doc is None:
        from pathlib import Path

        _cfg_doc = tomllib.loads((Path(__file__).resolve().parents[1] / "systemd" / "fsgw.toml").read_text())
    return json.loads(json.dumps(_cfg_doc))


def _example_map() -> dict:
    global _map_doc
    if _map_doc is None:
        _map_doc = json.loads(sample_map_path("urban_crossing").read_text())
    return json.loads(json.dumps(_map_doc))


_VALUES = [None, True, False, 0, -1, 1, 2 ** 63, -2 ** 70, 0.5, -0.0, float("nan"), float("inf"), -1e308, "",
           "x", "tcp/0.0.0.0:7447", "tcp/127.0.0.1:1", "sample:nope", "../../etc/passwd", [], [1, 2], [[0, 0]],
           [[0, 0], [0, 0]], [[0, 0], [1e9, 0]], {}, {"a": 1}, "é" * 50]


def _mutated(doc, data: bytes):
    """Replace, delete or add values at paths chosen by ``data``."""
    i = 0
    while i + 2 <= len(data):
        op, sel = data[i], data[i + 1]
        i += 2
        node = doc
        for _ in range(op % 5):                           # walk down
            if isinstance(node, dict) and node:
                keys = sorted(node, key=str)
                child = node[keys[sel % len(keys)]]
                if not isinstance(child, (dict, list)) or not child:
                    break
                node = child
            elif isinstance(node, list) and node:
                child = node[sel % len(node)]
                if not isinstance(child, (dict, list)) or not child:
                    break
                node = child
            sel = (sel * 31 + 7) & 0xFF
        val = _VALUES[(op >> 3) % len(_VALUES)]
        if isinstance(node, dict) and node:
            keys = sorted(node, key=str)
            k = keys[sel % len(keys)]
            if op & 4:
                del node[k]
            else:
                node[k] = val
        elif isinstance(node, list) and node:
            j = sel % len(node)
            if op & 4:
                node.pop(j)
            else:
                node[j] = val
    return doc
