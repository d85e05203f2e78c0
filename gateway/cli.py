"""``fsgw`` command line: one function per subcommand.

``run`` (the service), ``check-config`` and ``demo`` (the closed-loop scenario suite, in-process).
"""

from __future__ import annotations

import argparse
import sys



def cmd_demo(args: argparse.Namespace) -> int:
    """The embedded default: the scenario library closed-loop, the gateway and the simulator on an
    in-process bus (no hardware, no root); prints the results table and writes a plot per run."""
    import warnings
    from pathlib import Path

    warnings.filterwarnings("ignore")
    from hil_sim.cli import _expectations
    from hil_sim.plots import plot_run
    from hil_sim.report import table
    from hil_sim.runner import run_scenario
    from hil_sim.scenario import library, load_scenario

    out = Path(args.plot)
    results, problems = [], []
    names = args.scenario or library()
    for name in names:
        sc = load_scenario(name)
        print(f"running {name} ({sc.duration:.0f} s simulated) ...", file=sys.stderr, flush=True)
        r = run_scenario(sc, record=True)
        results.append(r)
        plot_run(r, sc.road(), out / f"{name}.png")
        problems += [f"{name}: {m}" for m in _expectations(sc, r)]
    print(table(results))
    print(f"\nplots written to {out.resolve()}/")
    for p in problems:
        print(f"expectation not met: {p}")
    return 1 if problems or any(r.collision for r in results) else 0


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
          f"budget {cfg.budget_s * 1e3:.0f} ms, "
          f"zenoh {'on ' + ','.join(cfg.zenoh.listen) if cfg.zenoh.enabled else 'off'}")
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
    p = sub.add_parser("demo", help="closed-loop demo: the scenario library, gateway + simulator in-process")
    p.add_argument("--plot", default="fsgw-demo-plots", help="directory for the plots (default ./fsgw-demo-plots)")
    p.add_argument("scenario", nargs="*", help="scenario names (default: the whole library)")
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
