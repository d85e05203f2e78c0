"""The Foxglove live view ([foxglove] listen): a WebSocket client (the `websockets` package, speaking
Foxglove's protocol itself) subscribes to the gateway's topics and decodes what arrives."""

import base64
import json
import socket
import struct
import threading
import time

import pytest
from websockets.sync.client import connect

from gateway.config import CanConfig, Config, ConfigError, EndpointConfig, ZenohConfig, parse_config
from gateway.foxglove_view import FoxgloveView
from tests.gateway.harness import Loop, car

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _protobuf(schema_name: str, schema_b64: str):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file:
        pool.Add(fd)
    return message_factory.MessageFactory(pool).GetPrototype(pool.FindMessageTypeByName(schema_name)).FromString


def _advertised(ws, topics: set[str], timeout: float = 10.0) -> dict:
    found, end = {}, time.monotonic() + timeout
    while set(found) < topics and time.monotonic() < end:
        msg = ws.recv(timeout=max(0.1, end - time.monotonic()))
        if isinstance(msg, str):
            doc = json.loads(msg)
            if doc.get("op") == "advertise":
                found.update({ch["topic"]: ch for ch in doc["channels"] if ch["topic"] in topics})
    return found


def test_a_client_receives_the_scene_and_the_cycles_live():
    lp = Loop(obstacles=[car(70.0, -1.75, 6.0, obj_id=4)])
    view = FoxgloveView(lp.road, lp.cfg.params.vehicle, listen=("127.0.0.1", 0))
    lp.gw.diag = view
    try:
        with connect(f"ws://127.0.0.1:{view.port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
            chans = _advertised(ws, {"/fsgw/scene", "/fsgw/cycle"})
            assert set(chans) == {"/fsgw/scene", "/fsgw/cycle"}
            assert chans["/fsgw/scene"]["schemaName"] == "foxglove.SceneUpdate"
            assert chans["/fsgw/scene"]["encoding"] == "protobuf" and chans["/fsgw/cycle"]["encoding"] == "json"
            subs = {1: chans["/fsgw/cycle"], 2: chans["/fsgw/scene"]}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k, "channelId": ch["id"]}
                                                                     for k, ch in subs.items()]}))
            time.sleep(0.5)                                  # the subscription is in place
            lp.run(30)
            scene = _protobuf("foxglove.SceneUpdate", chans["/fsgw/scene"]["schema"])
            cycles, entities = [], set()
            end = time.monotonic() + 15.0
            while (len(cycles) < 30 or not {"ego", "objects", "trajectory"} <= entities) and time.monotonic() < end:
                msg = ws.recv(timeout=max(0.1, end - time.monotonic()))
                if isinstance(msg, bytes) and msg[0] == 1:   # message data: op, subscription, log time, payload
                    sub, t_ns = struct.unpack_from("<IQ", msg, 1)
                    body = msg[13:]
                    if sub == 1:
                        cycles.append((t_ns, json.loads(body)))
                    else:
                        entities |= {e.id for e in scene(body).entities}
    finally:
        view.close()
        lp.close()
    assert len(cycles) >= 30 and [d["cycle"] for _, d in cycles][:30] == list(range(1, 31))
    assert all(t == round(d["t"] * 1e9) for t, d in cycles)
    assert cycles[-1][1]["mode"] == "NOMINAL"
    assert {"lanes", "ego", "objects", "trajectory"} <= entities


def test_the_service_reports_a_port_in_use_and_bad_config():
    from gateway import service

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        cfg = Config(zenoh=ZenohConfig(enabled=False), can=CanConfig("virtual", "fsgw-foxglove-busy"),
                     foxglove=EndpointConfig(listen=f"127.0.0.1:{busy.getsockname()[1]}"))
        with pytest.raises(ConfigError, match="foxglove.listen: cannot listen"):
            service.run_service(cfg, threading.Event())
    with pytest.raises(ConfigError, match="not a loopback address"):
        parse_config({"foxglove": {"listen": "192.0.2.1:8765"}})
    assert parse_config({}).foxglove.listen == ""


def test_a_queued_tap_delivers_in_order_survives_its_errors_and_drops_the_oldest():
    from gateway.taps import QueuedTap, fan_out

    got, gate = [], threading.Event()

    def slow(kind, payload):
        gate.wait(5)
        if payload == 3:
            raise ValueError("a broken viewer")
        got.append(payload)

    tap = QueuedTap(slow, maxlen=4)
    for i in range(10):                       # the consumer is blocked: the queue keeps the newest four
        tap("cycle", i)
    gate.set()
    tap.close()
    assert tap.dropped >= 5 and got == sorted(got) and got[-1] == 9 and 3 not in got
    seen = []
    both = fan_out(None, lambda k, p: seen.append(("a", p)), lambda k, p: seen.append(("b", p)))
    both("cycle", 1)
    assert seen == [("a", 1), ("b", 1)] and fan_out(None, None) is None
