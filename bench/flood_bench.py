"""A flood of foreign frames against the command's timing: lock-step runs of a library scenario on the
virtual bus, with and without FLOOD foreign frames (ID 0x3A5) queued before every cycle's inputs.

    python bench/flood_bench.py [--flood 10000] [--scenario leader-brake] [--pairs 2] [--json PATH]

Per cycle: the time from the cycle's start to its GatewayCommand on the bus (``command_ms``, wall) and the
main thread's CPU time of the whole cycle (frames read before the command are bounded,
gateway/app.py PRE_COMMAND_FRAMES; the rest are read after it). Runs alternate without / with the flood
(``pairs`` of each), so the machine's load hits both alike. On SocketCAN the kernel filters drop such
frames before they reach the process (gateway/service.py); this is the virtual bus, where they do not.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from bench import StepTimer, write_json  # noqa: E402
from hil_sim.runner import run_scenario  # noqa: E402
from hil_sim.scenario import load_scenario  # noqa: E402

FOREIGN = can.Message(arbitration_id=0x3A5, data=bytes(8), is_extended_id=False)
_chan = itertools.count()


def one_run(scenario: str, flood: int) -> dict:
    ch = f"fsgw-flood-{next(_chan)}"
    buses = [can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
             for _ in range(3)]
    gw_bus, sim_bus, attacker = buses
    command_ms: list[float] = []
    timer = StepTimer()

    def after_cycle(gw, t, cmd) -> None:
        command_ms.append(gw.last_record.command_ms)
        for _ in range(flood):                     # queued before the next cycle's inputs
            attacker.send(FOREIGN)

    try:
        r = run_scenario(load_scenario(scenario), bus_pair=(gw_bus, sim_bus), on_gateway=timer,
                         on_cycle=after_cycle)
    finally:
        for b in buses:
            b.shutdown()
    gw = timer.gateway
    return {"command_ms": command_ms[1:], "cpu_ms": timer.cpu_ms[1:], "collision": r.collision,
            "interventions": r.interventions, "nominal_share": r.nominal_share,
            "rejected_unknown_id": gw.stats.rejected["unknown_id"]}


def _dist(x: list[float]) -> dict:
    return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flood", type=int, default=10000)
    ap.add_argument("--scenario", default="leader-brake")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    runs = {"quiet": [], "flood": []}
    for _ in range(args.pairs):
        runs["quiet"].append(one_run(args.scenario, 0))
        runs["flood"].append(one_run(args.scenario, args.flood))
    res = {"scenario": args.scenario, "flood_frames_per_cycle": args.flood}
    for label, rs in runs.items():
        res[label] = {"command_ms": _dist(sum((r["command_ms"] for r in rs), [])),
                      "cycle_cpu_ms": _dist(sum((r["cpu_ms"] for r in rs), [])),
                      "collisions": sum(r["collision"] for r in rs),
                      "interventions": [r["interventions"] for r in rs],
                      "nominal_share": [round(r["nominal_share"], 3) for r in rs],
                      "rejected_unknown_id": sum(r["rejected_unknown_id"] for r in rs)}
    q, f = res["quiet"]["command_ms"], res["flood"]["command_ms"]
    res["command_later_ms"] = {"median": f["median"] - q["median"], "p99": f["p99"] - q["p99"]}
    for label in runs:
        row = res[label]
        print(f"{label:5s}: cycle start -> command median {row['command_ms']['median']:.2f} ms, p99 "
              f"{row['command_ms']['p99']:.2f} ms; cycle CPU median {row['cycle_cpu_ms']['median']:.1f} ms, p99 "
              f"{row['cycle_cpu_ms']['p99']:.1f} ms; interventions {row['interventions']}, NOMINAL "
              f"{row['nominal_share']}, collisions {row['collisions']}, foreign rejected {row['rejected_unknown_id']}")
    print(f"with {args.flood} foreign frames per cycle the command leaves {res['command_later_ms']['median']:+.2f} ms "
          f"(median), {res['command_later_ms']['p99']:+.2f} ms (p99) later")
    if args.json:
        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
