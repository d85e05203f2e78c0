"""``fsgw`` command line: one function per subcommand.

``run`` (the service), ``record`` (a CAN bus to a log file), ``check-config``, ``keygen`` (SecOC keys),
``replay-scene`` (a scene the independent check refused), and the diagnostics viewers ``dash`` (web) and
``top`` (terminal). Installed packages add subcommands through the ``fsgw.commands`` entry points: ``demo``
(the closed-loop scenario suite, in-process) comes from ``hil_sim.demo``.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points
from importlib.metadata import version as package_version

PLUGIN_GROUP = "fsgw.commands"     # entry points: a function that adds one subcommand to ``fsgw``'s parser



def cmd_check_config(args: argparse.Namespace) -> int:
    """Validate a configuration file (and the map it names); print a summary or the error."""
    from .config import ConfigError
    from .resources import load_config, road_map

    try:
        cfg = load_config(args.file)
        road = road_map(cfg)
    except (ConfigError, ValueError) as exc:
        print(f"fsgw: invalid configuration: {exc}", file=sys.stderr)
        return 2
    print(f"{args.file}: OK - vehicle {cfg.vehicle_id}, CAN {cfg.can.interface}:{cfg.can.channel} "
          f"(FD {cfg.can.fd}), map {road.name} ({len(road.lanes)} lanes), period {cfg.period_s * 1e3:.0f} ms, "
          f"budget {cfg.budget_s * 1e3:.0f} ms, "
          f"zenoh {'on ' + ','.join(cfg.zenoh.listen) if cfg.zenoh.enabled else 'off'}, "
          f"secoc {'on (' + cfg.secoc.key_file + ')' if cfg.secoc.enabled else 'off'}")
    return 0


def cmd_keygen(args: argparse.Namespace) -> int:
    """Write a new SecOC key file (one random AES-128 key per node), mode 0600, optionally chowned to the
    service user; never overwrites."""
    import os
    import pwd

    from .secoc import Keys, write_keys

    try:
        owner = pwd.getpwnam(args.owner) if args.owner else None
        write_keys(args.file, Keys.generate())
        if owner is not None:
            os.chown(args.file, owner.pw_uid, owner.pw_gid)
    except (KeyError, OSError) as exc:
        print(f"fsgw: cannot write the key file: {exc}", file=sys.stderr)
        return 2
    print(f"{args.file}: SecOC keys for every node written (mode 0600); give each node its key")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run the gateway service until SIGTERM/SIGINT."""
    import logging

    from .config import ConfigError
    from .resources import load_config, road_map
    from .record import RecordError
    from .service import run_service

    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cfg = load_config(args.config)
        road = road_map(cfg)
    except (ConfigError, ValueError) as exc:
        print(f"fsgw: invalid configuration: {exc}", file=sys.stderr)
        return 2
    try:
        return run_service(cfg, road=road)
    except (RecordError, ConfigError) as exc:   # the [record] file cannot be written, [metrics] cannot listen
        print(f"fsgw: {exc}", file=sys.stderr)
        return 2


def cmd_record(args: argparse.Namespace) -> int:
    """Record a CAN bus to a log file until SIGTERM/SIGINT or ``--duration``; the bus from ``--config`` or
    ``--interface``/``--channel``. Prints the number of frames recorded."""
    import threading

    import can

    from .config import ConfigError
    from .record import RecordError, RotatingRecorder, record
    from .resources import load_config
    from .runtime import stop_on_signals

    try:
        cfg = load_config(args.config) if args.config else None
        recorder = RotatingRecorder(args.out, max_bytes=int(args.max_mb * 1e6), max_seconds=args.max_minutes * 60)
    except (ConfigError, RecordError, OSError) as exc:
        print(f"fsgw record: {exc}", file=sys.stderr)
        return 2
    interface = args.interface or (cfg.can.interface if cfg else "virtual")
    channel = args.channel or (cfg.can.channel if cfg else "fsgw")
    fd = cfg.can.fd if cfg else True
    kw = {"fd": fd} if interface in ("socketcan", "udp_multicast") else {}
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        bus = can.Bus(interface=interface, channel=channel, ignore_config=True, **kw)
    except (can.CanError, OSError, ValueError) as exc:
        recorder.stop()
        print(f"fsgw record: cannot open {interface}:{channel}: {exc}", file=sys.stderr)
        return 2
    try:
        n = record(bus, recorder, stop, args.duration)
    finally:
        bus.shutdown()
        recorder.stop()
    print(f"{n} frames recorded to {args.out}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay recorded CAN logs (a directory: every log in it) through this gateway in lock-step; a report
    per log and the fleet's totals (JSON to stdout or ``--json``; ``--html``: a page with plots too; ``--ray``:
    the logs as tasks on a Ray cluster). Exit 1 if a log's replayed commands differ from its recorded ones,
    2 on a bad input."""
    import json
    from pathlib import Path

    from .config import ConfigError
    from .fleet import config_for, expand_logs, fleet_report, replay_on_ray
    from .replay import ReplayError

    if args.ray and Path(args.ray).exists():           # --ray DIR: the optional address was a log
        args.logs, args.ray = [args.ray, *args.logs], ""
    logs = expand_logs(args.logs)
    if not logs:
        print("fsgw replay: no log given (or none in the directories given)", file=sys.stderr)
        return 2
    if args.ray is not None and (args.html or args.mcap):
        print("fsgw replay: --html and --mcap are per log; run them without --ray", file=sys.stderr)
        return 2
    try:
        if args.ray is not None:
            replayed, reports = None, replay_on_ray(logs, args.config, args.ray or None, progress=not args.quiet)
        else:
            replayed = [_replay_one(log, config_for(log, args.config), args.mcap, len(logs)) for log in logs]
            reports = [r.as_dict() for r in replayed]
    except (ConfigError, ReplayError, OSError) as exc:
        print(f"fsgw replay: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"fsgw replay: --ray needs Ray: pip install 'fsgw[fleet]' ({exc})", file=sys.stderr)
        return 2
    if args.html:
        from .report_page import render

        Path(args.html).write_text(render(replayed), encoding="utf-8")
    fleet = fleet_report(reports)
    doc = {"logs": reports, "interventions": fleet["interventions"], "fleet": fleet}
    text = json.dumps(doc, indent=1, default=str)
    if args.json:
        Path(args.json).write_text(text + "\n")
    else:
        print(text)
    _print_rows(reports, fleet)
    if fleet["logs_failed"]:
        return 2
    return 1 if any(r.get("commands_differing") for r in reports) else 0


def _print_rows(reports: list[dict], fleet: dict) -> None:
    for r in reports:
        if "error" in r:
            print(f"{r['log']}: {r['error']}", file=sys.stderr)
            continue
        print(f"{r['log']}: {r['cycles']} cycles, verified {r['verified']}/{r['verifications']}, "
              f"{len(r['interventions'])} interventions, commands compared {r['commands_compared']}, "
              f"differing {r['commands_differing']}", file=sys.stderr)
    if len(reports) > 1:
        per_h = fleet["interventions_per_hour"]
        print(f"fleet: {fleet['logs']} logs, {fleet['hours']:.2f} h, {fleet['km']:.1f} km, "
              f"{fleet['interventions']} interventions"
              + (f" ({per_h:.1f} per hour)" if per_h is not None else ""), file=sys.stderr)


def _replay_one(log: str, cfg, mcap: str | None, logs: int):
    """One log replayed; with ``mcap``, its scene written there (OUT-<log>.mcap when there are several)."""
    from pathlib import Path

    from .config import ConfigError
    from .replay import replay
    from .resources import road_map

    if not mcap:
        return replay(log, cfg)
    try:
        from .foxglove_view import FoxgloveView
    except ImportError as exc:
        raise ConfigError("--mcap needs foxglove-sdk: pip install 'fsgw[foxglove]'") from exc
    out = Path(mcap) if logs == 1 else Path(mcap).with_name(f"{Path(mcap).stem}-{Path(log).stem}.mcap")
    view = FoxgloveView(road_map(cfg), cfg.params.vehicle, mcap_path=str(out))
    try:
        return replay(log, cfg, tap=view)
    finally:
        view.close()


def cmd_replay_scene(args: argparse.Namespace) -> int:
    """Verify a scene the independent check refused again (a file the gateway wrote to adoption.scene_dir):
    the recorded trajectory and this verifier's verdict, each against the independent check. Exit 1 if this
    verifier's verdict fails it too (the inconsistency is reproduced), 0 if not, 2 on a bad file."""
    from verifier import Verifier

    from .independent import IndependentCheck
    from .scenes import read_scene

    try:
        road, params, scene, returned, violation = read_scene(args.file)
    except (OSError, ValueError, KeyError) as exc:
        print(f"fsgw replay-scene: {exc}", file=sys.stderr)
        return 2
    v = Verifier(road, params)
    verdict = v.verify(scene)
    occ, frame = v.full_occupancy(), v.last_route.frame if v.last_route else None
    print(f"recorded: {violation}")
    if occ is None or frame is None:
        print(f"this verifier: {verdict.reason} (no occupancy: the scene does not reach the prediction)")
        return 0
    check = IndependentCheck(road, params)
    again = check.check(returned, occ, frame, scene)
    print(f"recorded trajectory, checked again: {again.describe() if again else 'no violation'}")
    print(f"this verifier: {verdict.reason}")
    if not verdict.verified:
        return 0
    found = check.check(verdict.trajectory, occ, frame, scene)
    print(f"its trajectory, checked: {found.describe() if found else 'no violation'}")
    return 1 if found else 0


def _source(args: argparse.Namespace):
    from .dash.source import ZenohSource
    from .dash.store import FleetStore

    store = FleetStore()
    src = ZenohSource(store, args.connect or ["tcp/127.0.0.1:7447"], args.zenoh_listen or [],
                      root_ca=args.tls_root_ca)
    src.start()
    return store, src


def cmd_dash(args: argparse.Namespace) -> int:
    """Serve the live web dashboard of every gateway reachable on the Zenoh endpoints."""
    import logging
    import signal
    import threading

    from .dash.server import DashServer, parse_listen

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        addr = parse_listen(args.listen)
    except ValueError as exc:
        print(f"fsgw dash: {exc}", file=sys.stderr)
        return 2
    store, src = _source(args)
    try:
        server = DashServer(addr, store, allowed_hosts=tuple(args.allow_host or ()))
    except OSError as exc:
        src.close()
        print(f"fsgw dash: cannot listen on {args.listen}: {exc}", file=sys.stderr)
        return 2
    print(f"fsgw dash: {server.url} (zenoh: {', '.join(src.connect)})", flush=True)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: threading.Thread(target=server.shutdown, daemon=True).start())
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.stopping.set()
        server.server_close()
        src.close()
    return 0


def cmd_top(args: argparse.Namespace) -> int:
    """Mode, verdict, cycle-time percentiles, faults and interventions per vehicle, in the terminal."""
    from .dash.top import run_top

    store, src = _source(args)
    try:
        run_top(store, args.interval, args.iterations)
    except KeyboardInterrupt:
        pass
    finally:
        src.close()
    return 0


def _add_replay(sub) -> None:
    p = sub.add_parser("replay", help="replay recorded CAN logs through this gateway (lock-step); a report each")
    p.add_argument("logs", nargs="*", metavar="LOG", help="python-can logs (.blf .asc .log .csv .mf4) or directories")
    p.add_argument("--config", help="the live gateway's configuration (map, parameters, SecOC keys); default: "
                                    "LOG.toml beside each log if there is one")
    p.add_argument("--json", metavar="PATH", help="write the report here instead of stdout")
    p.add_argument("--html", metavar="PATH", help="also write the report as an HTML page with plots")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="replay the logs as tasks on a Ray cluster (ADDRESS, e.g. ray://head:10001 or auto; none: "
                        "a local one; needs fsgw[fleet])")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--mcap", metavar="OUT", help="also write the replayed scene for Foxglove (OUT-<log>.mcap for "
                                                  "several logs; needs fsgw[foxglove])")
    p.set_defaults(func=cmd_replay)


def _add_viewers(sub) -> None:
    for name, func, helptext in (("dash", cmd_dash, "web dashboard of the gateways' Zenoh diagnostics"),
                                 ("top", cmd_top, "terminal view of the gateways' Zenoh diagnostics")):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="Zenoh endpoint of a gateway (repeatable; default tcp/127.0.0.1:7447)")
        p.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                       help="also listen for gateways connecting to this viewer")
        p.add_argument("--tls-root-ca", metavar="PEM", help="CA certificate for tls/ gateway endpoints")
        if name == "dash":
            p.add_argument("--listen", default="127.0.0.1:8765", help="HTTP address (default 127.0.0.1:8765)")
            p.add_argument("--allow-host", action="append", metavar="NAME",
                           help="a host name the page may be reached by besides IP addresses and localhost "
                                "(repeatable)")
        else:
            p.add_argument("--interval", type=float, default=0.5, help="refresh period in s")
            p.add_argument("--iterations", type=int, default=None, help="stop after N refreshes")
        p.set_defaults(func=func)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fsgw", description="fail-safe verification gateway")
    ap.add_argument("--version", action="version", version=f"%(prog)s {package_version('fsgw')}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for ep in entry_points(group=PLUGIN_GROUP):       # e.g. ``demo`` from hil_sim: the gateway imports no simulator
        ep.load()(sub)
    p = sub.add_parser("run", help="run the gateway service")
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error", "critical"],
                   type=str.lower, help="log threshold (default info)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("record", help="record a CAN bus to a log file (BLF, ASC, candump .log, CSV, MF4)")
    p.add_argument("out", help="the log file; its suffix picks the format (.blf .asc .log .csv .mf4)")
    p.add_argument("--config", help="take the bus from this configuration file")
    p.add_argument("--interface", help="python-can interface (default: the config's, else virtual)")
    p.add_argument("--channel", help="channel (default: the config's, else fsgw)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--max-mb", type=float, default=0.0, help="roll over to a new file at this size (0: never)")
    p.add_argument("--max-minutes", type=float, default=0.0, help="... or after this much recorded time")
    p.set_defaults(func=cmd_record)
    _add_replay(sub)
    p = sub.add_parser("check-config", help="validate a configuration file")
    p.add_argument("file")
    p.set_defaults(func=cmd_check_config)
    p = sub.add_parser("keygen", help="write a new SecOC key file (mode 0600)")
    p.add_argument("file")
    p.add_argument("--owner", help="chown it to this user (the service's)")
    p.set_defaults(func=cmd_keygen)
    p = sub.add_parser("replay-scene", help="verify again a scene the independent check refused")
    p.add_argument("file", help="a scene file from adoption.scene_dir")
    p.set_defaults(func=cmd_replay_scene)
    _add_viewers(sub)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
