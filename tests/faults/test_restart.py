"""SIGKILL of the gateway process and a restart, closed loop over udp_multicast inside a network namespace
(the gateway is `fsgw run`, its own process): no command while it is dead (the simulated vehicle's own
watchdog brakes), the first commands after the restart are STANDSTILL until something is verified again,
then NOMINAL; no collision. The run lasts in wall-clock time, unlike the lock-step runs, so its events are
placed by what happened rather than by the clock: the kill comes 3 s after the vehicle first received
NOMINAL (a start slowed by a busy machine does not decide the outcome), and the scenario runs 90 s on a
1.6 km road so that the restarted gateway still has time to verify: with both cores busy, a gateway's
first NOMINAL came 22 s after its start (its real-time verifications missing their budget), and the
restarted one needs as long again."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from hil_sim.scenario import load_scenario
from hil_sim.transports import run_external

ROOT = Path(__file__).resolve().parents[2]


def long_road(tmp: Path) -> Path:
    """The sample two-lane road stretched to 1.6 km (cruise at 12 m/s for 90 s stays on it)."""
    doc = json.loads((ROOT / "verifier" / "maps" / "straight_2lane_shoulder.json").read_text())
    for lane in doc["lanes"]:
        lane["centerline"] = [[4.0 * x, y] for x, y in lane["centerline"]]
    doc["name"] = "straight_2lane_shoulder_1600m"
    path = tmp / "long_road.json"
    path.write_text(json.dumps(doc))
    path.chmod(0o644)
    return path


def test_sigkill_and_restart(tmp_path):
    assert os.geteuid() == 0, "this test creates a network namespace: it needs root (CI runs as root)"
    sc = dataclasses.replace(load_scenario("cruise"), map=str(long_road(tmp_path)), duration=90.0)
    r = run_external(sc, "udp_multicast", log_dir=tmp_path, kill_after_nominal=3.0, restart_after=1.0)
    tr = r.trace
    log = (tmp_path / "gateway.log").read_text()[-3000:]
    assert "killed_at" in tr, f"the gateway never became NOMINAL, so it was not killed; its log ends:\n{log}"
    killed, restarted = tr["killed_at"], tr["restarted_at"]
    cmds = list(zip(tr["cmd_t"], tr["cmd_mode"]))
    before = [m for t, m in cmds if killed - 2.5 < t < killed]
    assert 1 in before, f"the gateway was not NOMINAL before the kill: {before}"
    gap = [t for t, _ in cmds if killed + 0.1 < t < restarted]
    assert not gap, f"commands while the gateway was dead: {gap[:5]}"
    after = [(t, m) for t, m in cmds if t >= restarted]
    assert after, "no command after the restart"
    assert after[0][1] == 0, f"first command after the restart is mode {after[0][1]}, not STANDSTILL"
    nominal = [t for t, m in after if m == 1]
    assert nominal, f"never NOMINAL again after the restart; the gateway's log ends:\n{log}"
    first_nominal = nominal[0]
    assert all(m == 0 for t, m in after if t < first_nominal)   # STANDSTILL until verified, nothing else
    assert not r.collision
    doc = {"killed_at_s": killed, "restarted_at_s": restarted, "first_command_after_restart_s": after[0][0] - restarted,
           "standstill_commands_before_nominal": sum(1 for t, m in after if t < first_nominal),
           "nominal_after_restart_s": first_nominal - restarted, "collision": r.collision}
    print(doc)
    out = Path(os.environ.get("FSGW_ARTIFACTS", ROOT / "artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "restart.json").write_text(json.dumps(doc))
