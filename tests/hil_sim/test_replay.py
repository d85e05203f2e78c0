"""``fsgw replay``: logs of lock-step runs, recorded by the gateway's RecordingBus (``hil-sim run --record``)
and by a separate recorder on the bus (``fsgw record``), replay through a fresh gateway to the commands
they had live; a gateway with other parameters is told apart; the report counts what the live run did."""

from __future__ import annotations

import html
import json
import threading
import tomllib
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import can
import pytest

from gateway.cli import main
from gateway.config import parse_config
from gateway.resources import load_config, road_map
from gateway.record import RotatingRecorder, record
from gateway.replay import ReplayReport, Series, replay
from gateway.report_page import render
from hil_sim.recording_log import replay_config, run_recorded
from hil_sim.runner import run_scenario
from hil_sim.scenario import load_scenario


@pytest.fixture(scope="module")
def cut_in_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("replay") / "cut-in.blf"
    live, cfg = run_recorded(load_scenario("cut-in"), log)
    return live, log, cfg


def test_a_recorded_run_replays_to_its_live_commands(cut_in_log):
    live, log, cfg = cut_in_log
    rep = replay(log, load_config(cfg)).as_dict()
    assert rep["commands_compared"] == rep["cycles"] > 150
    assert rep["commands_differing"] == 0 and rep["same_commands_as_recorded"]
    assert len(rep["interventions"]) == live.interventions > 0
    assert all(i["reason"] for i in rep["interventions"])
    assert 0 < rep["verified"] < rep["verifications"]
    assert set(rep["time_in_mode_s"]) >= {"NOMINAL", "FAILSAFE"}


def test_other_parameters_are_told_apart(cut_in_log, tmp_path):
    _, log, cfg = cut_in_log
    data = tomllib.loads(Path(cfg).read_text())
    data["verifier"] = {"failsafe": {"delta_brake": 0.6}}
    rep = replay(log, parse_config(data, base=Path(cfg).parent)).as_dict()
    assert rep["commands_differing"] > 0 and rep["first_difference"] is not None


def test_fsgw_replay_cli(cut_in_log, tmp_path):
    _, log, cfg = cut_in_log
    out = tmp_path / "report.json"
    assert main(["replay", str(log), "--config", str(cfg), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["logs"][0]["same_commands_as_recorded"] and doc["interventions"] == len(doc["logs"][0]["interventions"])


def test_a_log_from_a_separate_recorder_replays_too(tmp_path):
    """fsgw record's view: a third node on the bus, every frame received (is_rx), stamped by the bus."""
    sc = load_scenario("cut-in")
    ch = "replay-third-node"
    buses = [can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
             for _ in range(3)]
    log = tmp_path / "third.asc"
    rec, stop = RotatingRecorder(log), threading.Event()
    t = threading.Thread(target=record, args=(buses[2], rec, stop))
    t.start()
    try:
        live = run_scenario(sc, bus_pair=(buses[0], buses[1]))
    finally:
        stop.set()
        t.join(10)
        rec.stop()
        for b in buses:
            b.shutdown()
    rep = replay(log, load_config(replay_config(sc, log))).as_dict()
    assert rep["commands_compared"] > 150 and rep["commands_differing"] == 0
    assert len(rep["interventions"]) == live.interventions


def test_a_log_of_inputs_only_is_stepped_every_period(cut_in_log, tmp_path):
    """A vehicle bus recorded without the gateway: stepped every period from the first input."""
    _, log, cfg = cut_in_log
    inputs = tmp_path / "inputs.asc"
    rec = RotatingRecorder(inputs)
    for m in can.LogReader(str(log)):
        if m.is_rx:
            rec.on_message_received(m)
    rec.stop()
    rep = replay(inputs, load_config(cfg)).as_dict()
    assert rep["commands_compared"] == 0 and rep["cycles"] > 150
    assert rep["verified"] > 0.5 * rep["verifications"] > 50


def test_a_corrupt_log_is_a_clear_error(cut_in_log, tmp_path):
    _, log, cfg = cut_in_log
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"LOGG" + bytes(range(256)) * 4)
    assert main(["replay", str(bad), "--config", str(cfg)]) == 2
    garbled = tmp_path / "garbled.asc"                  # not hex: the reader skips it, nothing to replay
    garbled.write_text("date Mon Dec 21 00:00:00.000 am 2026\nbase hex  timestamps absolute\n 0.1 1 200 Rx d 8 zz\n")
    assert main(["replay", str(garbled), "--config", str(cfg)]) == 2
    assert main(["replay", str(tmp_path / "missing.blf"), "--config", str(cfg)]) == 2


class _Page(HTMLParser):
    """The tags of a page with their attributes, and its text."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self._open: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs), tuple(self._open)))
        self._open.append(f"{tag}.{dict(attrs).get('class', '')}")

    def handle_endtag(self, tag):
        while self._open and not self._open.pop().startswith(tag + "."):
            pass

    def handle_data(self, data):
        self.text.append(data)

    def inside(self, tag: str, within: str) -> list[dict]:
        return [a for t, a, ctx in self.tags if t == tag and within in ctx]


def test_fsgw_replay_html_page(cut_in_log, tmp_path):
    """The page: one summary, the interventions as table rows, the mode bands covering the whole timeline,
    an intervention marker in each of the three panels, axis labels with units, nothing loaded from
    elsewhere."""
    _, log, cfg = cut_in_log
    page, out = tmp_path / "report.html", tmp_path / "report.json"
    assert main(["replay", str(log), "--config", str(cfg), "--json", str(out), "--html", str(page)]) == 0
    rep = json.loads(out.read_text())["logs"][0]
    p = _Page()
    p.feed(page.read_text())
    rows = p.inside("tr", "table.interventions")
    assert len(rows) == 1 + len(rep["interventions"]) > 1                     # header + one per intervention
    bands = p.inside("rect", "svg.modes")
    assert {b["data-mode"] for b in bands} >= {"NOMINAL", "FAILSAFE"}
    covered = sum(float(b["width"]) for b in bands)
    assert covered == pytest.approx(900 - 70 - 20, abs=len(bands))          # the whole time axis, once
    for panel in ("svg.modes", "svg.cycle-time", "svg.time-to-react"):
        marks = [a for a in p.inside("line", panel) if a.get("stroke") == "#d32f2f"]
        assert len(marks) == len(rep["interventions"]), panel
    traces = {a["class"]: a["points"].split() for a in p.inside("polyline", "svg.cycle-time")}
    assert len(traces["cycle"]) == rep["cycles"]
    live = _live_cycle_times_us(log)                    # the live gateway's GatewayStatus, read independently
    assert len(traces["live-cycle"]) == len(live) > rep["cycles"] // 3
    assert rep["live_cycle_ms_median"] == pytest.approx(sorted(live)[len(live) // 2] / 1e3)
    assert len(p.inside("circle", "svg.time-to-react")) == rep["verified"]
    text = " ".join(p.text)
    assert "time [s]" in text and "compute [ms]" in text and "time-to-react [s]" in text
    assert "intervention" in text and "FAILSAFE" in text and "budget" in text
    assert "live gateway's compute time (GatewayStatus)" in _legend(page.read_text())
    assert not [a for t, a, _ in p.tags if t == "script" or str(a.get("src", "")).startswith("http")
                or str(a.get("href", "")).startswith("http")]


def _legend(page: str) -> list[str]:
    """The names in a page's legend."""
    import re

    legend = re.search(r"<p class='legend'>(.*?)</p>", page).group(1)
    return [html.unescape(n) for n in re.findall(r"</i>([^<]*)</span>", legend)]


def _live_cycle_times_us(log) -> list[int]:
    import cantools

    db = cantools.database.load_file(str(Path(__file__).resolve().parents[2] / "gateway" / "fsgw.dbc"))
    status = db.get_message_by_name("GatewayStatus")
    return [status.decode(bytes(m.data))["CycleTimeUs"] for m in can.LogReader(str(log))
            if m.arbitration_id == status.frame_id]


def test_a_single_long_cycle_does_not_flatten_the_cycle_time_plot():
    """One 1.8 s cycle among 20 ms ones: the axis ends near the budget, the spike is marked at the top."""
    s = Series()
    for i in range(200):
        s.add(SimpleNamespace(t=0.05 * i, mode="NOMINAL", cycle_ms=1800.0 if i == 100 else 20.0, budget_ms=30.0,
                              time_to_react=2.0, adopted=True))
    p, page = _Page(), render([ReplayReport(log="spike", cycles=200, series=s)])
    p.feed(page)
    assert _legend(page) == ["NOMINAL", "wall time per replayed cycle (its budget is the work model's)",
                            "budget (dashed)", "time-to-react"]
    assert len(p.inside("path", "svg.cycle-time")) == 1                     # the clipped spike
    ys = [float(xy.split(",")[1]) for xy in p.inside("polyline", "svg.cycle-time")[0]["points"].split()]
    budget_y = float(p.inside("line", "svg.cycle-time")[0]["y1"])          # the dashed budget line
    axis_y = 130 - 25                                                       # the panel's time axis
    ordinary = {y for i, y in enumerate(ys) if i != 100}
    assert len(ordinary) == 1 and budget_y < ordinary.pop() < axis_y - 15  # 20 ms: visible, under the budget
    assert min(ys) == 10.0                                                  # the spike, clipped at the top


def _decoders(reader):
    """Per schema id, bytes -> message: protobuf schemas through google.protobuf's descriptor pool (the
    schema data is a FileDescriptorSet), JSON ones through json; independent of the writer."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    out = {}
    for sid, schema in reader.get_summary().schemas.items():
        if schema.encoding == "protobuf":
            fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for fd in fds.file:
                pool.Add(fd)
            cls = message_factory.MessageFactory(pool).GetPrototype(pool.FindMessageTypeByName(schema.name))
            out[sid] = cls.FromString
        else:
            out[sid] = json.loads
    return out


def test_fsgw_replay_writes_the_scene_as_mcap(cut_in_log, tmp_path):
    from mcap.reader import make_reader

    _, log, cfg = cut_in_log
    out, mcap_path = tmp_path / "report.json", tmp_path / "cut-in.mcap"
    assert main(["replay", str(log), "--config", str(cfg), "--json", str(out), "--mcap", str(mcap_path)]) == 0
    rep = json.loads(out.read_text())["logs"][0]
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        decode = _decoders(reader)
        channels = reader.get_summary().channels
        topics = {ch.topic: reader.get_summary().schemas[ch.schema_id].name for ch in channels.values()}
        assert topics == {"/fsgw/scene": "foxglove.SceneUpdate", "/fsgw/cycle": "fsgw.Cycle"}
        msgs = [(channels[m.channel_id].topic, m.log_time, decode[channels[m.channel_id].schema_id](m.data))
                for _, _, m in reader.iter_messages(log_time_order=True)]
    cycles = [(t, d) for topic, t, d in msgs if topic == "/fsgw/cycle"]
    assert len(cycles) == rep["cycles"]
    assert [d["cycle"] for _, d in cycles] == list(range(1, rep["cycles"] + 1))
    assert all(t == round(d["t"] * 1e9) for t, d in cycles)              # message times are the log's
    assert {d["mode"] for _, d in cycles} >= {"NOMINAL", "FAILSAFE"}
    assert sum(d["verdict"] == "VERIFIED" for _, d in cycles) == rep["verified"]
    entities = {}
    for topic, t, m in msgs:
        if topic == "/fsgw/scene":
            for e in m.entities:
                assert e.frame_id == "map"
                entities.setdefault(e.id, []).append((t, e))
    assert set(entities) == {"lanes", "ego", "objects", "trajectory"}
    assert len(entities["ego"]) == rep["cycles"] and len(entities["trajectory"]) == rep["verified"]
    lanes = entities["lanes"][0][1]
    assert len(lanes.lines) == 2 * len(road_map(load_config(cfg)).lanes)       # two boundaries per lane
    traj = entities["trajectory"][-1][1]
    assert len(traj.lines) == 2 and all(len(ln.points) >= 2 for ln in traj.lines)   # intended, fail-safe
    # the cut-in car is in the scene: a box of a car's size ahead of the ego at some point
    assert any(len(e.cubes) and 3.0 < e.cubes[0].size.x < 6.0 for _, e in entities["objects"])
