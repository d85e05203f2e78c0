"""``fsgw`` command line: one function per subcommand.

Implemented so far: ``demo`` (the paper's three experiments through the verifier, printed as a table).
The closed-loop demo with the gateway and the simulator on an in-process bus arrives with hil_sim.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the verifier on the paper's experiments and print what it decided."""
    from verifier import Verifier
    from verifier.examples import cut_in_scene, pedestrian_scene, static_obstacle_scene

    rows = []
    ok = True
    for name, fn, expect in (("static obstacle (VI-A)", static_obstacle_scene, "brake"),
                             ("cut-in (VI-B)", cut_in_scene, "evade_right"),
                             ("pedestrian (VI-C)", pedestrian_scene, "evade_left")):
        road, scene = fn()
        verdict = Verifier(road).verify(scene)
        fs = verdict.failsafe
        man = fs.maneuver.value if fs else "-"
        ok &= verdict.verified and man == expect
        lat = float(np.max(np.abs(fs.trajectory.v ** 2 * fs.trajectory.kappa))) if fs else float("nan")
        rows.append((name, "yes" if verdict.verified else "no", f"{verdict.time_to_react:.2f}", man,
                     fs.target_lane if fs else "-", f"{fs.trajectory.v[-1]:.1f}" if fs else "-", f"{lat:.1f}",
                     f"{verdict.timings_ms.get('total', float('nan')):.1f}"))
    head = ("scenario", "verified", "t_TTR [s]", "fail-safe", "lane", "v_end [m/s]", "max a_lat", "ms")
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    for r in [head] + rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    return 0 if ok else 1


def cmd_check_config(args: argparse.Namespace) -> int:
    """Validate a configuration file (and the map it names); print a summary or the error."""
    from .config import ConfigError, load_config

    try:
        cfg = load_config(args.file)
        road = cfg.road_map()
    except (ConfigError, ValueError) as exc:
        print(f"fsgw: invalid configuration: {exc}", file=sys.stderr)
        return 2
    print(f"{args.file}: OK - vehicle {cfg.vehicle_id}, CAN {cfg.can.interface}:{cfg.can.channel} "
          f"(FD {cfg.can.fd}), map {road.name} ({len(road.lanes)} lanes), period {cfg.period_s * 1e3:.0f} ms, "
          f"budget {cfg.budget_s * 1e3:.0f} ms, zenoh {'on ' + ','.join(cfg.zenoh.listen) if cfg.zenoh.enabled else 'off'}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run the gateway service until SIGTERM/SIGINT."""
    import logging

    from .config import ConfigError, load_config
    from .service import run_service

    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cfg = load_config(args.config)
        cfg.road_map()
    except (ConfigError, ValueError) as exc:
        print(f"fsgw: invalid configuration: {exc}", file=sys.stderr)
        return 2
    return run_service(cfg)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fsgw", description="fail-safe verification gateway")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("demo", help="run the paper's experiments through the verifier")
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("run", help="run the gateway service")
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--log-level", default="info")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("check-config", help="validate a configuration file")
    p.add_argument("file")
    p.set_defaults(func=cmd_check_config)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
