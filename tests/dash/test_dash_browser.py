"""End to end in a real headless Chromium: the HIL simulator with the gateway publishing over Zenoh,
`fsgw dash`, and the page's DOM as the user sees it."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from .conftest import ARTIFACTS, ROOT, fetch_json, free_port


def long_scenario(tmp: Path, base: str, duration: float) -> str:
    """A library scenario with a longer duration (so the gateway is still running when we stop it)."""
    src = (ROOT / "hil_sim" / "scenarios" / f"{base}.toml").read_text()
    lines = [f"duration = {duration}" if ln.startswith("duration =") else ln for ln in src.splitlines()]
    p = tmp / f"{base}-long.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def new_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 1100})
    errors: list = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    return page, errors


def cycle_of(card, timeout: float = 20.0) -> int:
    """The cycle number shown on a vehicle's card (waits for the first cycle record)."""
    end = time.monotonic() + timeout
    while True:
        text = card.locator(".cycle").text_content()
        if text.isdigit() or time.monotonic() > end:
            return int(text)
        time.sleep(0.05)


def test_dashboard_follows_a_gateway_through_an_intervention_and_shows_it_lost(procs, browser, tmp_path):
    zp = free_port()
    sim = procs.gateway_sim(long_scenario(tmp_path, "static-obstacle", 60.0), "car1", zp)
    url = procs.dash(zp)
    page, errors = new_page(browser, url)
    car = page.locator('section.vehicle[data-vehicle="car1"]')
    car.locator('.alive[data-state="alive"]').wait_for(timeout=30_000)
    c1 = cycle_of(car)
    time.sleep(1.0)
    c2 = cycle_of(car)
    assert c2 > c1, f"cycle counter did not advance: {c1} -> {c2}"
    # the malicious planner accelerates towards the static obstacle: the gateway intervenes
    car.locator('.mode[data-mode="FAILSAFE"]').wait_for(timeout=40_000)
    row = car.locator("table.interventions tr.intervention").first
    row.wait_for(timeout=10_000)
    cells = row.locator("td").all_text_contents()
    assert float(cells[0]) > 0 and int(cells[1]) > 0          # time and cycle of the intervention
    assert cells[2].endswith(" s") and float(cells[2][:-2]) >= 0  # time-to-react of the trajectory in execution
    assert cells[3]                                           # the reason
    assert int(car.locator(".ninterventions").text_content()) >= 1
    # the plot data is there: the cycle-time series and a verified trajectory reached the page
    snap = fetch_json(url + "api/fleet")
    v = snap["vehicles"][0]
    assert len(v["series"]) > 20 and v["trajectory"] and len(v["trajectory"]["failsafe"]) > 1
    for _ in range(50):                                       # the lanes are republished every 3 s
        if fetch_json(url + "api/map?vid=car1")["lanes"]:
            break
        time.sleep(0.1)
    else:
        raise AssertionError("the lanes were not published")
    time.sleep(1.0)                                           # let the canvases draw once more
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "dash.png"
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000
    print(f"screenshot: {shot}")
    # stop the gateway the hard way (no clean undeclare of its liveliness token)
    sim.kill()
    t_kill = time.monotonic()
    car.locator('.alive[data-state="lost"]').wait_for(timeout=10_000)
    lost_after = time.monotonic() - t_kill
    print(f"vehicle shown lost {lost_after:.2f} s after SIGKILL of the gateway")
    assert lost_after <= 2.0
    assert car.get_attribute("data-alive") == "false"
    assert not errors, errors


def test_two_gateways_at_once_in_the_page_and_in_top(procs, browser, tmp_path):
    za, zb = free_port(), free_port()
    procs.gateway_sim(long_scenario(tmp_path, "static-obstacle", 40.0), "car-a", za)
    procs.gateway_sim(long_scenario(tmp_path, "leader-brake", 40.0), "car-b", zb)
    url = procs.dash(za, zb)
    page, errors = new_page(browser, url)
    for vid in ("car-a", "car-b"):
        page.locator(f'section.vehicle[data-vehicle="{vid}"] .alive[data-state="alive"]').wait_for(timeout=30_000)
    before = {vid: cycle_of(page.locator(f'section.vehicle[data-vehicle="{vid}"]')) for vid in ("car-a", "car-b")}
    time.sleep(1.0)
    for vid in ("car-a", "car-b"):
        assert cycle_of(page.locator(f'section.vehicle[data-vehicle="{vid}"]')) > before[vid]
    assert page.locator("section.vehicle").count() == 2
    assert page.locator("section.vehicle h2.vid").all_text_contents() == ["car-a", "car-b"]
    out = subprocess.run([sys.executable, "-m", "gateway.cli", "top", "--connect", f"tcp/127.0.0.1:{za}",
                          "--connect", f"tcp/127.0.0.1:{zb}", "--iterations", "8", "--interval", "0.5"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().split("\n\n")[-1]
    print(last)
    rows = {ln.split()[0]: ln.split() for ln in last.splitlines() if ln.startswith("car-")}
    assert set(rows) == {"car-a", "car-b"}
    for r in rows.values():
        assert r[1] == "alive" and r[2] in ("STANDSTILL", "NOMINAL", "FAILSAFE") and int(r[4]) > 0
    assert not errors, errors


def test_malformed_and_oversized_payloads_are_counted_and_dropped(procs, browser):
    import zenoh

    zl = free_port()
    url = procs.dash(extra=("--zenoh-listen", f"tcp/127.0.0.1:{zl}"))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zl}"]))
    conf.insert_json5("listen/endpoints", "[]")
    s = zenoh.open(conf)
    try:
        token = s.liveliness().declare_token("fsgw/good/alive")
        # the puts below must not race the peer connection: wait until the viewer has seen the token
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            if any(v["vid"] == "good" for v in fetch_json(url + "api/fleet")["vehicles"]):
                break
            time.sleep(0.05)
        page, errors = new_page(browser, url)
        good = {"schema": 1, "vehicle_id": "good", "cycle": 1, "t": 1.0, "mode": "NOMINAL", "verdict": "VERIFIED",
                "reason": "ok", "time_to_react": 1.2, "faults": [], "stages_ms": {"total": 3.0}, "cycle_ms": 4.0,
                "budget_ms": 30.0, "ego": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 5.0}}
        garbage = [("fsgw/good/diag/cycle", b"{not json"),
                   ("fsgw/good/diag/cycle", b"[1, 2, 3]"),
                   ("fsgw/good/diag/cycle", json.dumps(dict(good, cycle="seven")).encode()),
                   ("fsgw/good/diag/cycle", json.dumps(dict(good, mode="<img src=x onerror=alert(1)>")).encode()),
                   ("fsgw/good/diag/cycle", json.dumps(dict(good, faults={"a": 1})).encode()),
                   ("fsgw/good/diag/cycle", b"[" * 100000 + b"]" * 100000),
                   ("fsgw/good/diag/cycle", b"\xff\xfe\x00garbage"),
                   ("fsgw/good/diag/trajectory",
                    json.dumps({"x": [1, 2], "y": [1], "failsafe_start_index": 0}).encode()),
                   ("fsgw/good/diag/map", json.dumps({"lanes": "everything"}).encode()),
                   ("fsgw/good/diag/status", b"null"),
                   ("fsgw/good/diag/cycle", b" " * (2 * 1024 * 1024)),        # oversized
                   ("fsgw/" + "v" * 100 + "/diag/cycle", json.dumps(good).encode()),   # vehicle id too long
                   ("fsgw/good/diag/unknown", b"{}")]
        # BLOCK: the default congestion control drops samples behind the 2 MB one, and the counts below are
        # exact
        block = zenoh.CongestionControl.BLOCK
        for k, body in garbage:
            s.put(k, body, congestion_control=block)
        for i in range(2, 40):
            s.put("fsgw/good/diag/cycle", json.dumps(dict(good, cycle=i, t=float(i))).encode(),
                  congestion_control=block)
            time.sleep(0.02)
        card = page.locator('section.vehicle[data-vehicle="good"]')
        card.locator('.alive[data-state="alive"]').wait_for(timeout=20_000)
        page.wait_for_function("() => document.querySelector('section.vehicle .cycle').textContent === '39'",
                               timeout=10_000)
        snap = fetch_json(url + "api/fleet")
        c = snap["counters"]
        print(c)
        assert c["malformed"] >= 9 and c["oversized"] == 1 and c["bad_vehicle_id"] == 1
        assert c["unknown_key"] >= 1 and c["accepted"] == 38
        assert [v["vid"] for v in snap["vehicles"]] == ["good"]
        assert card.locator(".mode").text_content() == "NOMINAL"
        assert int(page.locator("#counters").get_attribute("data-malformed")) >= 9
        assert page.locator("img").count() == 0                    # payload text is never parsed as HTML
        assert not errors, errors
        token.undeclare()
        card.locator('.alive[data-state="lost"]').wait_for(timeout=5_000)
    finally:
        s.close()


def test_a_long_cycle_is_clipped_and_a_restart_is_a_new_run(browser):
    """Fed a known stream: one 1.8 s cycle among 30 ms-budget cycles does not set the axis (it ends at
    three budgets and marks the cycle), and a gateway whose cycle count starts again is shown as a new run."""
    import threading

    from gateway.dash.server import DashServer
    from gateway.dash.store import FleetStore

    store = FleetStore()
    srv = DashServer(("127.0.0.1", 0), store, interval=0.1)
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()

    def cycle(i: int, t: float, ms: float) -> bytes:
        return json.dumps({"cycle": i, "t": t, "mode": "NOMINAL", "verdict": "VERIFIED", "reason": "",
                           "time_to_react": 1.0, "faults": [], "stages_ms": {"total": ms}, "cycle_ms": ms,
                           "budget_ms": 30.0, "ego": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 10.0}}).encode()
    try:
        for i in range(100):
            assert store.ingest("fsgw/car9/diag/cycle", cycle(i, 10 + 0.05 * i, 1800.0 if i == 50 else 8.0))
        objs = [{"id": 1, "class": "CAR", "x": 20.0, "y": 0.0, "yaw": 0.0, "v": 9.0, "length": 4.5, "width": 1.9},
                {"id": 2, "class": "PEDESTRIAN", "x": 30.0, "y": 4.0, "yaw": 0.0, "v": 1.0, "length": 0.8,
                 "width": 0.8},
                {"id": 3, "class": "CAR", "x": 900.0, "y": 0.0, "yaw": 0.0, "v": 9.0, "length": 4.5, "width": 1.9}]
        assert store.ingest("fsgw/car9/diag/objects", json.dumps({"t": 15.0, "count": 3, "objects": objs}))
        page, errors = new_page(browser, srv.url)
        card = page.locator('section.vehicle[data-vehicle="car9"]')
        card.locator("canvas.xy[data-objects='2']").wait_for(timeout=20_000)    # the one 900 m away is off view
        card.locator("canvas.stages[data-clipped='1']").wait_for(timeout=20_000)
        assert float(card.locator("canvas.stages").get_attribute("data-ymax")) == 37.5     # 1.25 budgets
        assert card.locator(".run").text_content() == ""
        for i in range(1, 30):                         # the restarted process counts from 1 again
            store.ingest("fsgw/car9/diag/cycle", cycle(i, 20 + 0.05 * i, 9.0))
        card.locator('.run[data-run="2"]').wait_for(timeout=20_000)
        assert "restarted" in card.locator(".run").text_content()
        card.locator("canvas.stages[data-clipped='0']").wait_for(timeout=20_000)   # the old run's spike is gone
        assert not errors, errors
        page.close()
    finally:
        srv.stop()
