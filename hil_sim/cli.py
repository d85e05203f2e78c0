"""``hil-sim``: run a scenario or a batch of a randomized family closed-loop against the gateway.

    hil-sim run SCENARIO [--transport virtual|udp_multicast|socketcan] [--plot DIR] [--json PATH]
    hil-sim batch FAMILY --seeds N [--start S] [--duration S] [--json PATH] [--no-gateway] [--jobs J | --ray [ADDR]]
    hil-sim faults [--full] [--md PATH]
    hil-sim replay-study FILES... [--json PATH] [--plots DIR] [--egos N] [--jobs J]
    hil-sim run-recording FILE --ego ID [--start T] [--plot DIR] [--json PATH]
    hil-sim list
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import sys
import time
import warnings
from importlib.metadata import version as package_version
from pathlib import Path


def run_seed(family: str, seed: int, gateway: bool = True, duration: float | None = None):
    """One seed of a family closed loop (``duration``: this long instead of the family's) [RunResult]."""
    warnings.filterwarnings("ignore")
    from .runner import run_scenario
    from .scenario import family as fam

    sc = fam(family, seed)
    return run_scenario(sc if duration is None else dataclasses.replace(sc, duration=duration), gateway=gateway)


def _one(args):
    return run_seed(*args)


def run_batch(family: str, seeds: range, gateway: bool = True, jobs: int = 2, progress=True,
              duration: float | None = None, ray: str | None = None):
    """The seeds' runs in order, on ``jobs`` local processes or, with ``ray`` (a cluster's address, "" for a
    new local one), as tasks on Ray (``fsgw[fleet]``)."""
    work = [(family, s, gateway, duration) for s in seeds]
    if ray is not None:
        from gateway.fleet import map_on_ray

        return map_on_ray(run_seed, work, ray or None, progress, f"batch {family}", " seeds")
    results = []
    t0 = time.perf_counter()
    ctx = mp.get_context("fork" if sys.platform != "win32" else "spawn")
    with ctx.Pool(max(1, jobs)) as pool:
        for i, r in enumerate(pool.imap(_one, work), 1):
            results.append(r)
            if progress and (i % 10 == 0 or i == len(work)):
                el = time.perf_counter() - t0
                print(f"  [{i}/{len(work)}] {el:.0f} s elapsed, ~{el / i * (len(work) - i):.0f} s left, "
                      f"collisions {sum(x.collision for x in results)}", file=sys.stderr, flush=True)
    return results


def cmd_run(a) -> int:
    from .report import table
    from .runner import run_scenario
    from .scenario import load_scenario, unmet_expectations

    sc = load_scenario(a.scenario)
    if a.transport != "virtual":
        from .transports import run_external

        runs = [run_external(sc, a.transport, channel=a.channel, log_dir=Path(a.log_dir) if a.log_dir else None)]
    else:
        from .runner import diagnostics_config

        cfg = diagnostics_config(a.zenoh, a.vehicle_id)
        if a.record:
            from .recording_log import run_recorded

            run, replay_cfg = run_recorded(sc, a.record, record=bool(a.plot), realtime=a.realtime, config=cfg)
            runs = [run]
            print(f"CAN log: {a.record}; replay it with: fsgw replay {a.record} --config {replay_cfg}")
        else:
            runs = [run_scenario(sc, record=bool(a.plot), realtime=a.realtime, config=cfg)
                    for _ in range(max(1, a.repeat))]
    print(table(runs))
    if a.plot:
        from .plots import plot_run

        print(f"plot: {plot_run(runs[-1], sc.road(), Path(a.plot) / f'{sc.name}.png')}")
    if a.json:
        rows = [x.row() for x in runs]
        Path(a.json).write_text(json.dumps(rows[0] if len(rows) == 1 else rows, indent=2, default=str))
    failed = 0
    for i, run in enumerate(runs, 1):
        bad = unmet_expectations(sc, run)
        for msg in bad:
            print(f"expectation not met{f' (run {i})' if len(runs) > 1 else ''}: {msg}")
        failed += bool(bad) or run.collision
    return 1 if failed else 0


def cmd_batch(a) -> int:
    from .report import summary, table

    try:
        res = run_batch(a.family, range(a.start, a.start + a.seeds), gateway=not a.no_gateway, jobs=a.jobs,
                        duration=a.duration, ray=a.ray)
    except ImportError as exc:
        print(f"hil-sim batch: --ray needs Ray: pip install 'fsgw[fleet]' ({exc})", file=sys.stderr)
        return 2
    s = summary(res)
    if a.verbose:
        print(table(res))
    print(json.dumps(s))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(dict(s, family=a.family, gateway=not a.no_gateway,
                                                seeds=[a.start, a.start + a.seeds], duration=a.duration,
                                                collided=[r.name for r in res if r.collision],
                                                results=[r.row() for r in res]), indent=2, default=str))
    return 0


def cmd_faults(a) -> int:
    """The fault-injection matrix closed-loop (hil_sim/fault_matrix.py); prints and writes the table."""
    from .fault_matrix import cases, markdown, run_case

    rows = []
    sel = [c for c in cases() if (a.full or c.ci) and (not a.only or any(o in c.name for o in a.only))]
    for i, c in enumerate(sel, 1):
        r = run_case(c)
        rows.append(r)
        print(f"[{i}/{len(sel)}] {'pass' if r.ok else 'FAIL'}  {c.name}", file=sys.stderr, flush=True)
    md = markdown(rows)
    print(md)
    if a.md:
        Path(a.md).parent.mkdir(parents=True, exist_ok=True)
        Path(a.md).write_text(md)
    return 0 if all(r.ok for r in rows) else 1


def cmd_replay_study(a) -> int:
    """The open-loop study on recorded traffic (hil_sim/study.py) over CommonRoad files."""
    from .commonroad import CommonRoadError
    from .study_run import print_report, run_study, write_report

    try:
        report = run_study(a.files, a.speed_limit, a.period, a.jobs, progress=not a.quiet, egos=a.egos)
    except CommonRoadError as exc:
        print(f"hil-sim replay-study: {exc}", file=sys.stderr)
        return 2
    print_report(report)
    write_report(report, Path(a.json) if a.json else None, Path(a.plots) if a.plots else None)
    return 0


def cmd_run_recording(a) -> int:
    """Closed loop on a recording: one recorded vehicle replaced by the ego (hil_sim/recorded_loop.py)."""
    import tempfile

    from .commonroad import CommonRoadError, load_commonroad
    from .recorded_loop import RecordingError, recorded_scenario
    from .report import table
    from .runner import run_scenario

    try:
        rec = load_commonroad(a.file, default_speed_limit=a.speed_limit)
        sc = recorded_scenario(rec, a.ego, Path(tempfile.mkdtemp(prefix="fsgw-recording-")), t_start=a.start)
    except (CommonRoadError, RecordingError, KeyError) as exc:
        print(f"hil-sim run-recording: {exc}", file=sys.stderr)
        return 2
    r = run_scenario(sc, record=bool(a.plot))
    print(table([r]))
    print(f"NOMINAL {100 * r.nominal_share:.1f} % of the cycles; collisions of the ego's fault: {int(r.ego_fault)}")
    if a.plot:
        from .plots import plot_run

        print(f"plot: {plot_run(r, sc.road(), Path(a.plot) / f'{rec.name}-{a.ego}.png')}")
    if a.json:
        Path(a.json).write_text(json.dumps(r.row(), indent=2, default=str))
    return 1 if r.ego_fault else 0


def cmd_list(a) -> int:
    from .scenario import SCENARIO_DIR, library, load_scenario

    for name in library():
        print(f"{name:18s} {load_scenario(name).description}")
    fams = sorted(p.stem for p in (SCENARIO_DIR / "families").glob("*.toml"))
    print("families:", ", ".join(fams))
    return 0


def main(argv=None) -> int:
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    ap = argparse.ArgumentParser(prog="hil-sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"%(prog)s {package_version('fsgw')}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run", help="run one scenario (a library name or a TOML file)")
    p.add_argument("scenario")
    p.add_argument("--transport", default="virtual", choices=["virtual", "udp_multicast", "socketcan"])
    p.add_argument("--channel", default=None, help="socketcan interface (default vcan0)")
    p.add_argument("--log-dir", metavar="DIR", help="with --transport: keep the gateway process's log here")
    p.add_argument("--plot", metavar="DIR")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--realtime", action="store_true", help="pace the simulation by the wall clock")
    p.add_argument("--zenoh", metavar="ENDPOINT", action="append",
                   help="publish the gateway's diagnostics over Zenoh, listening on ENDPOINT (e.g. tcp/127.0.0.1:7447)")
    p.add_argument("--vehicle-id", default="sim", help="vehicle id in the diagnostics keys (default sim)")
    p.add_argument("--repeat", type=int, default=1, help="run the scenario N times in a row, each judged")
    p.add_argument("--record", metavar="LOG", help="record the gateway's CAN traffic (.blf .asc .log .csv), with "
                   "LOG's .toml beside it to replay it (fsgw replay)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("batch", help="run seeds of a randomized family")
    p.add_argument("family")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--no-gateway", action="store_true", help="control experiment: execute the planner directly")
    p.add_argument("--jobs", type=int, default=2, help="local worker processes (default 2)")
    p.add_argument("--duration", type=float, metavar="S", help="each run this long [s] (default: the family's)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the seeds as tasks on the Ray cluster at ADDRESS (none: a new local one; "
                   "pip install 'fsgw[fleet]')")
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=cmd_batch)
    p = sub.add_parser("faults", help="the fault-injection matrix (closed loop, in-process)")
    p.add_argument("--full", action="store_true", help="every case (default: the CI subset)")
    p.add_argument("--only", action="append", help="cases whose name contains this (repeatable)")
    p.add_argument("--md", metavar="PATH", help="write the table as Markdown")
    p.set_defaults(func=cmd_faults)
    p = sub.add_parser("replay-study", help="verify recorded traffic open loop (CommonRoad files)")
    p.add_argument("files", nargs="+", help="CommonRoad scenario files (XML)")
    p.add_argument("--json", metavar="PATH", help="write the report (per file, overall, every cycle)")
    p.add_argument("--plots", metavar="DIR", help="write the plots there")
    p.add_argument("--period", type=float, default=0.5, help="seconds between verified cycles (default 0.5)")
    p.add_argument("--speed-limit", type=float, default=36.1,
                   help="m/s for lanelets without a MAX_SPEED sign (default 36.1, 130 km/h)")
    p.add_argument("--jobs", type=int, default=2, help="files verified in parallel")
    p.add_argument("--egos", type=int, metavar="N", help="only the first N recorded vehicles of each file as the ego")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_replay_study)
    p = sub.add_parser("run-recording", help="closed loop on a recording: one recorded car replaced by the ego")
    p.add_argument("file", help="a CommonRoad scenario file (XML)")
    p.add_argument("--ego", type=int, required=True, help="the recorded vehicle the ego replaces (its id)")
    p.add_argument("--start", type=float, help="recording time to start at (default: the vehicle's first record)")
    p.add_argument("--speed-limit", type=float, default=36.1, help="m/s for lanelets without a MAX_SPEED sign")
    p.add_argument("--plot", metavar="DIR", help="write a plot of the run there")
    p.add_argument("--json", metavar="PATH", help="write the run's result")
    p.set_defaults(func=cmd_run_recording)
    p = sub.add_parser("list", help="the scenario library")
    p.set_defaults(func=cmd_list)
    a = ap.parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
