"""A flood of foreign frames, bus-off by injected error frames, and the CAN interface deleted and
recreated: on a real vcan0 in a virtme-ng VM, with `fsgw run` as its own process (kernel CAN filters for
the DBC's IDs). Asserted from the gateway's own frames on the bus (GatewayStatus.FaultFlags,
GatewayCommand): commands go on through the flood, BUS_ERROR is raised during the storm and cleared before
the interface goes, the process survives, it reopens the interface and commands again, and BUS_ERROR
clears. Timing inside the VM is meaningless (software emulation): the budget is widened so that
verification can finish there, and only order is asserted."""

from __future__ import annotations

import json
import sys
import textwrap

import pytest

from gateway.secoc import Keys, write_keys
from tests.vm import ROOT, run_in_vm

BUS_ERROR = 128


@pytest.mark.vm
def test_error_frames_and_interface_loss_on_real_vcan(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    cfg = out / "gw.toml"
    cfg.write_text(textwrap.dedent("""\
        vehicle_id = "vm"
        [can]
        interface = "socketcan"
        channel = "vcan0"
        fd = true
        [map]
        path = "sample:straight_2lane_shoulder"
        [cycle]
        period_ms = 500
        budget_ms = 450
        status_period_ms = 500
        [timeouts]
        ego_state_ms = 1000
        object_list_ms = 1500
        intended_traj_ms = 2000
        max_delay_ms = 1000
        [zenoh]
        enabled = false
        [secoc]
        enabled = true
        key_file = "{keys}"
        """).replace("{keys}", str(out / "secoc.keys")))
    write_keys(out / "secoc.keys", Keys.for_simulation())     # the feeder signs with the simulation keys
    cfg.chmod(0o644)
    log = run_in_vm(out, f"""\
        {sys.executable} -m gateway.cli run --config {cfg} > {out}/gateway.log 2>&1 &
        GW=$!
        {sys.executable} -m tests.faults.vm_bus_faults {out}/timeline.json
        echo $? > {out}/feeder_rc
        kill -0 $GW && echo alive > {out}/gw_alive
        kill -TERM $GW; wait $GW; echo $? > {out}/gw_rc
        echo done > {out}/rc
        """, timeout=1200)
    gwlog = (out / "gateway.log").read_text() if (out / "gateway.log").exists() else ""
    assert (out / "rc").exists(), f"the VM script did not finish:\n{log[-3000:]}\n{gwlog[-3000:]}"
    assert (out / "feeder_rc").read_text().strip() == "0", log[-3000:]
    assert (out / "gw_alive").exists(), f"the gateway died:\n{gwlog[-3000:]}"
    tl = json.loads((out / "timeline.json").read_text())
    ev = tl["events"]
    st = tl["status"]
    cmd = tl["cmd"]
    print({k: v for k, v in tl.items() if k not in ("cmd", "status")}, len(cmd), len(st))
    from tests.faults.vm_bus_faults import STORM

    storm_on, storm_off = STORM
    flood_on, flood_off = ev["flood_on"], ev["flood_off"]
    half = (flood_off - flood_on) / 2                 # commands go on through a flood of foreign frames
    during_flood = [m for t, m in cmd if flood_on + half <= t < flood_off]
    after_flood = [m for t, m in cmd if flood_off <= t < flood_off + half]
    assert during_flood and len(during_flood) >= 0.5 * len(after_flood), (len(during_flood), len(after_flood))
    during_storm = [f for t, f, _ in st if storm_on <= t < storm_off]
    assert any(f & BUS_ERROR for f in during_storm), "BUS_ERROR not raised by the error frames"
    before = [f for t, f, _ in st if storm_on - 4.0 <= t < storm_on]
    assert before and not any(f & BUS_ERROR for f in before)
    between = [f for t, f, _ in st if storm_off <= t < ev["deleted"]]     # order only: the VM lags by seconds
    settled = between[-3:]                                                # the last 1.5 s of statuses
    assert len(settled) == 3 and not any(f & BUS_ERROR for f in settled), f"BUS_ERROR did not clear: {between}"
    assert "Traceback" not in gwlog, gwlog[-3000:]
    assert "bus reopened" in gwlog and "bus receive failed" in gwlog, gwlog[-3000:]
    after = [(t, f) for t, f, _ in st if t > ev["recreated"]]
    assert after, "no GatewayStatus after vcan0 was recreated: the gateway did not reopen the interface"
    assert [c for c in cmd if c[0] > ev["recreated"]], "no GatewayCommand after vcan0 was recreated"
    t_first = after[0][0] - ev["recreated"]
    clear = [t for t, f in after if not f & BUS_ERROR]
    assert clear, "BUS_ERROR never cleared after the interface came back"
    modes_after = sorted({m for t, m in cmd if t > ev["recreated"] + 3})
    print(f"first status {t_first:.2f} s after recreation, BUS_ERROR clear after {clear[0] - ev['recreated']:.2f} s, "
          f"modes after: {modes_after}; modes before: {sorted({m for t, m in cmd if storm_on - 6 < t < storm_on})}")
    (ROOT / "artifacts").mkdir(exist_ok=True)
    (ROOT / "artifacts" / "vm_bus_faults.json").write_text(json.dumps({
        "bus_error_during_storm": True, "recreated_to_first_status_s": t_first,
        "recreated_to_bus_error_clear_s": clear[0] - ev["recreated"], "modes_before": sorted(
            {m for t, m in cmd if storm_on - 6 < t < storm_on}), "modes_after": modes_after}))
