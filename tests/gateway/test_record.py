"""CAN recording (gateway/record.py, ``fsgw record``, the service's ``[record]`` key): the frames come back
from python-can's LogReader in every writable format, rotation by size and by time loses none of them, and
a gateway run records both what it received and what it sent."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can
import can.interfaces.virtual as virtual
import pytest

from gateway.cli import main
from gateway.config import ConfigError, parse_config
from gateway.record import RecordError, RecordingBus, RotatingRecorder
from gateway.service import recorder_for


def frames(n: int, t0: float = 1000.0, dt: float = 0.01) -> list[can.Message]:
    return [can.Message(timestamp=t0 + i * dt, arbitration_id=0x100 + i % 7, is_extended_id=False,
                        data=bytes((i + k) % 256 for k in range(8)), is_fd=False) for i in range(n)]


def read_all(paths: list[Path]) -> list[can.Message]:
    out = []
    for p in sorted(paths, key=lambda q: q.stat().st_mtime_ns):
        out += list(can.LogReader(str(p)))
    return out


def same(a: list[can.Message], b: list[can.Message]) -> bool:
    return [(m.arbitration_id, bytes(m.data)) for m in a] == [(m.arbitration_id, bytes(m.data)) for m in b]


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
def test_every_format_reads_back(tmp_path, suffix):
    sent = frames(50)
    rec = RotatingRecorder(tmp_path / f"drive{suffix}")
    for m in sent:
        rec.on_message_received(m)
    rec.stop()
    back = list(can.LogReader(str(tmp_path / f"drive{suffix}")))
    assert same(back, sent)
    assert back[-1].timestamp - back[0].timestamp == pytest.approx(0.49, abs=0.01)


def test_rotation_by_size_keeps_every_frame_in_order(tmp_path):
    sent = frames(3000)
    rec = RotatingRecorder(tmp_path / "drive.log", max_bytes=20_000)
    for m in sent:
        rec.on_message_received(m)
    rec.stop()
    files = list(tmp_path.glob("drive*.log"))
    assert len(files) >= 4 and rec.rollover_count == len(files) - 1
    assert same(read_all(files), sent)


def test_rotation_by_recorded_time(tmp_path):
    sent = frames(1000, dt=0.01)                      # 10 s of recorded time
    rec = RotatingRecorder(tmp_path / "drive.asc", max_seconds=3.0)
    for m in sent:
        rec.on_message_received(m)
    rec.stop()
    files = list(tmp_path.glob("drive*.asc"))
    assert len(files) == 4                            # 0-3, 3-6, 6-9, 9-10 s
    assert same(read_all(files), sent)


def test_an_unknown_format_is_refused():
    with pytest.raises(RecordError, match="unknown log format"):
        RotatingRecorder("/tmp/drive.pcap")


def test_a_gateway_run_records_its_inputs_and_outputs(tmp_path):
    from hil_sim.runner import run_scenario
    from hil_sim.scenario import load_scenario

    rec = RotatingRecorder(tmp_path / "run.blf")
    run_scenario(load_scenario("cut-in"), wrap_gateway_bus=lambda bus, clock: RecordingBus(bus, rec))
    rec.stop()
    msgs = list(can.LogReader(str(tmp_path / "run.blf")))
    ids_rx = {m.arbitration_id for m in msgs if m.is_rx}
    ids_tx = {m.arbitration_id for m in msgs if not m.is_rx}
    assert {0x100, 0x110, 0x120} <= ids_rx            # EgoState, object list header, intended trajectory header
    assert {0x200, 0x220} <= ids_tx                   # GatewayCommand, GatewayStatus
    assert len(msgs) == rec.count > 1000


def test_fsgw_record_on_a_virtual_bus(tmp_path):
    out = tmp_path / "cli.asc"
    rc = []
    t = threading.Thread(target=lambda: rc.append(main(["record", str(out), "--interface", "virtual",
                                                         "--channel", "rec-test", "--duration", "3"])))
    t.start()
    end = time.monotonic() + 30.0                      # the recorder has opened its bus (slow on a busy machine)
    while not virtual.channels.get("rec-test") and time.monotonic() < end:
        time.sleep(0.01)
    with can.Bus(interface="virtual", channel="rec-test", ignore_config=True) as bus:
        for m in frames(20):
            bus.send(m)
    t.join(10)
    assert rc == [0]
    assert same(list(can.LogReader(str(out))), frames(20))


def test_the_record_key(tmp_path):
    cfg = parse_config({"record": {"path": "logs/can.blf", "max_mb": 50, "max_minutes": 10}}, base=tmp_path)
    assert cfg.record.path == str(tmp_path / "logs" / "can.blf")
    rec = recorder_for(cfg)
    assert rec is not None and rec.max_bytes == 50_000_000 and rec.max_seconds == 600.0
    rec.stop()
    assert recorder_for(parse_config({})) is None
    with pytest.raises(ConfigError, match="record.path"):
        parse_config({"record": {"path": "can.pcap"}})
