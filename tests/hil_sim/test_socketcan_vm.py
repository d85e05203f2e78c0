"""Real SocketCAN: boot a Debian kernel with virtme-ng under qemu, create vcan0 (CAN FD), run the gateway
and the simulator as separate processes on it, capture the bus with candump, and check the capture with
cantools against gateway/fsgw.dbc: the outcome, and a valid CRC, counter and SecOC MAC on every gateway
frame.
Timing inside the VM is meaningless (software emulation): only functional properties are asserted.
candump itself can lose frames when the emulated CPU falls behind (a CI run saw one counter gap): it runs
with a large receive buffer and reports its socket's drops (-d), and a counter gap passes only when the
capture's own drop count accounts for it."""

import json
import math
import re
import sys

import can
import cantools
import pytest
from cantools.autosar import compute_profile2_crc

from gateway.codec import Codec
from gateway.secoc import Keys, Node, inputs_view
from tests.vm import ROOT, run_in_vm


@pytest.mark.vm
def test_socketcan_hil_in_a_vm(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    log = run_in_vm(out, f"""\
        candump -L -d -r 8388608 vcan0 > {out}/capture.log &
        DUMP=$!
        {sys.executable} -m hil_sim.cli run static-obstacle --transport socketcan --channel vcan0 --log-dir {out} \\
            --json {out}/result.json
        echo $? > {out}/sim_rc
        sleep 0.5
        kill $DUMP
        echo done > {out}/rc
        """, timeout=1800)
    gwlog = (out / "gateway.log").read_text() if (out / "gateway.log").exists() else ""
    assert (out / "rc").exists(), f"the VM script did not finish:\n{log[-3000:]}"
    assert (out / "result.json").exists(), f"the simulator failed:\n{log[-3000:]}\ngateway:\n{gwlog[-3000:]}"
    res = json.loads((out / "result.json").read_text())
    assert not res["collision"], res
    front = res["final"]["x"] + math.cos(res["final"]["yaw"]) * (4.5 - 0.75)
    assert front < 58.0 and res["final"]["v"] < 0.1          # stopped before the obstacle
    db = cantools.database.load_file(str(ROOT / "gateway" / "fsgw.dbc"), strict=True)
    own = {m.frame_id: m for m in db.messages if m.senders == ["FSGW"]}
    data_id = {m.frame_id: int(m.dbc.attributes["DataID"].value) for m in db.messages}
    sync = db.get_message_by_name("FreshnessSync").frame_id
    vehicle = Codec(secoc=inputs_view(Keys.for_simulation(), 0))    # checks the gateway's MACs (SecOC)
    synced = authenticated = 0
    last = {}
    n = {k: 0 for k in own}
    missing = 0                                     # gateway frames absent from the capture (counter gaps)
    capture = (out / "capture.log").read_text()
    drops = max((int(d) for d in re.findall(r"total drops (\d+)", capture)), default=0)
    for line in capture.splitlines():
        # (timestamp) vcan0 ID##FDATA   (CAN FD in candump -L: "##" then a flags nibble)
        parts = line.split()
        if len(parts) < 3 or "##" not in parts[2]:
            continue
        ident, rest = parts[2].split("##")
        fid = int(ident, 16)
        payload = bytes.fromhex(rest[1:])
        frame = can.Message(arbitration_id=fid, data=payload, is_fd=True, is_extended_id=False)
        if fid == sync and payload[2] == Node.FSGW.value:
            vehicle.decode(frame, 0.0)
            synced += 1
        if fid not in own:
            continue
        if synced:
            vehicle.decode(frame, 0.0)                  # raises DecodeError(Check.AUTH) on a bad MAC
            authenticated += 1
        m = own[fid]
        assert len(payload) == m.length
        assert payload[0] == compute_profile2_crc(payload, data_id[fid]), f"bad CRC in {m.name}: {line}"
        db.decode_message(fid, payload)
        c = payload[1] & 0xF
        if fid in last:
            gap = (c - last[fid] - 1) % 16
            assert c != last[fid], f"repeated counter in {m.name}: {line}"
            missing += gap
            assert missing <= drops, f"counter gap in {m.name}: {last[fid]} -> {c}, capture drops {drops}"
        last[fid] = c
        n[fid] += 1
    cmd = db.get_message_by_name("GatewayCommand").frame_id
    status = db.get_message_by_name("GatewayStatus").frame_id
    print({own[k].name: v for k, v in n.items()}, "capture drops:", drops, "frames missing:", missing)
    assert n[cmd] > 100 and n[status] > 20
    assert synced >= 2 and authenticated > 0.9 * sum(n.values())
