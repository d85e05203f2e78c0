"""``fsgw replay``: logs of lock-step runs, recorded by the gateway's RecordingBus (``hil-sim run --record``)
and by a separate recorder on the bus (``fsgw record``), replay through a fresh gateway to the commands
they had live; a gateway with other parameters is told apart; the report counts what the live run did."""

from __future__ import annotations

import json
import threading
import tomllib
from pathlib import Path

import can
import pytest

from gateway.cli import main
from gateway.config import load_config, parse_config
from gateway.record import RotatingRecorder, record
from gateway.replay import replay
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
