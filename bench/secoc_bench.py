"""SecOC's cost (gateway/secoc.py): per frame, signing and verifying against the plain E2E codec, and per
gateway cycle, the main thread's CPU time of a lock-step cycle with every frame signed against the same
runs unsigned.

    python bench/secoc_bench.py [--frames 2000] [--repeats 15] [--scenario dense-traffic] [--json PATH]

Per frame: the MAC alone (sign, verify) and the codec's encode and decode without and with SecOC,
medians and p99 over ``repeats`` alternating batches of ``frames`` frames, wall and CPU time. Per cycle:
the frames a gateway cycle receives and sends in a lock-step run of the scenario (signed; its verdicts
are the unsigned run's) times the MAC's cost, and both runs' main-thread CPU per cycle (in lock-step
this includes the verification, so their difference is within the noise).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import StepTimer, write_json  # noqa: E402
from gateway.codec import Codec  # noqa: E402
from hil_sim.frames import signing_codecs  # noqa: E402
from hil_sim.runner import run_scenario  # noqa: E402
from hil_sim.scenario import load_scenario  # noqa: E402

FRAMES = {"EgoState": {"TimestampMs": 5, "PosX": 10.0, "Speed": 8.0},
          "ObjectData": {"ListId": 1, "ObjIndex": 3, "ObjId": 7, "PosX": 40.0, "Speed": 9.0, "Length": 4.5},
          "VerifiedTrajPoint": {"TrajId": 1, "PointIndex": 4, "PosX": 12.0, "Speed": 8.0}}


def _batch(fn, frames: int) -> tuple[float, float]:
    """Wall and CPU microseconds per call of ``fn(k)`` over ``frames`` calls."""
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(frames):
        fn(k)
    return (time.perf_counter() - w0) / frames * 1e6, (time.process_time() - c0) / frames * 1e6


def _stats(rows: list[tuple[float, float]]) -> dict:
    wall, cpu = np.array(rows).T
    return {"wall_us": {"median": float(np.median(wall)), "p99": float(np.percentile(wall, 99))},
            "cpu_us": {"median": float(np.median(cpu)), "p99": float(np.percentile(cpu, 99))}}


def per_frame(frames: int, repeats: int) -> dict:
    """Per message: the MAC alone (sign, verify), and the codec's encode and decode without and with SecOC,
    measured in alternating batches (the machine's load hits both alike)."""
    return {name: _frame_costs(name, sig, frames, repeats) for name, sig in FRAMES.items()}


def _frame_costs(name: str, sig: dict, frames: int, repeats: int) -> dict:
    plain_tx, plain_rx = Codec(), Codec()
    tx, rx = _pair(name)
    node = tx.sender[name]
    rx.decode(tx.encode_sync(node, 0), 0.0)
    payload = bytearray(plain_tx.encode(name, sig, 0).data)
    data_id = tx.data_id[name]
    rows: dict[str, list] = {k: [] for k in ("sign", "verify", "encode_plain", "encode_secoc", "decode_plain",
                                             "decode_secoc")}
    for _ in range(repeats):
        unsigned = [plain_tx.encode(name, sig, k % 16) for k in range(frames)]
        rows["encode_plain"].append(_batch(lambda k: plain_tx.encode(name, sig, k % 16), frames))
        rows["encode_secoc"].append(_batch(lambda k: tx.encode(name, sig, k % 16), frames))
        rx.decode(tx.encode_sync(node, 0), 0.0)             # the frames above were not received
        fresh = [tx.encode(name, sig, k % 16) for k in range(frames)]
        rows["decode_plain"].append(_batch(lambda k: plain_rx.decode(unsigned[k], 0.0), frames))  # noqa: B023
        rows["decode_secoc"].append(_batch(lambda k: rx.decode(fresh[k], 0.0), frames))  # noqa: B023
        rows["sign"].append(_batch(lambda k: tx.secoc.sign(node, data_id, payload), frames))
        rows["verify"].append(_batch(lambda k: tx.secoc.mac(node, data_id, payload, k), frames))
    return {k: _stats(v) for k, v in rows.items()}


def _pair(name: str) -> tuple[Codec, Codec]:
    """The sender's codec and the receiver's, signing and verifying ``name``'s sender."""
    gw, vehicle = signing_codecs()
    return (gw, vehicle) if name.startswith("Verified") else (vehicle, gw)


def per_cycle(scenario: str) -> dict:
    return {label: _cycle_costs(scenario, signed) for label, signed in (("plain", False), ("secoc", True))}


def _cycle_costs(scenario: str, signed: bool) -> dict:
    timer = StepTimer()
    r = run_scenario(load_scenario(scenario), on_gateway=timer, signed=signed)
    gw, cpu = timer.gateway, timer.cpu_ms
    return {"cycles": len(cpu), "cpu_ms_per_cycle": {"median": float(np.median(cpu)),
                                                      "p99": float(np.percentile(cpu, 99))},
            "frames_in_per_cycle": gw.stats.frames / max(gw.stats.cycles, 1),
            "frames_out_per_cycle": sum(gw.tx.sent.values()) / max(gw.stats.cycles, 1),
            "interventions": r.interventions, "rejected": dict(gw.stats.rejected)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--scenario", default="dense-traffic")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    res = {"per_frame": per_frame(args.frames, args.repeats), "per_cycle": per_cycle(args.scenario),
           "scenario": args.scenario}
    for name, row in res["per_frame"].items():
        med = {k: v["cpu_us"]["median"] for k, v in row.items()}
        print(f"{name:18s} CPU per frame: MAC sign {med['sign']:.1f} us, verify {med['verify']:.1f} us "
              f"(p99 {row['verify']['cpu_us']['p99']:.1f}); encode {med['encode_plain']:.1f} -> "
              f"{med['encode_secoc']:.1f} us, decode {med['decode_plain']:.1f} -> {med['decode_secoc']:.1f} us")
    mac = np.mean([row["verify"]["cpu_us"]["median"] for row in res["per_frame"].values()])
    sec = res["per_cycle"]["secoc"]
    res["mac_cpu_ms_per_cycle"] = float(mac * (sec["frames_in_per_cycle"] + sec["frames_out_per_cycle"]) / 1e3)
    pf = res["per_frame"]
    d_in = np.mean([r["decode_secoc"]["cpu_us"]["median"] - r["decode_plain"]["cpu_us"]["median"] for r in pf.values()])
    d_out = np.mean([r["encode_secoc"]["cpu_us"]["median"] - r["encode_plain"]["cpu_us"]["median"]
                     for r in pf.values()])
    res["codec_cpu_ms_per_cycle"] = float((d_in * sec["frames_in_per_cycle"] + d_out * sec["frames_out_per_cycle"])
                                          / 1e3)
    print(f"per cycle: {sec['frames_in_per_cycle']:.1f} frames verified + {sec['frames_out_per_cycle']:.1f} signed; "
          f"the MACs {mac:.1f} us each = {res['mac_cpu_ms_per_cycle']:.2f} ms of CPU, the codec's whole "
          f"difference (+{d_in:.1f} us per decode, +{d_out:.1f} us per encode) = "
          f"{res['codec_cpu_ms_per_cycle']:.2f} ms of CPU")
    for label, row in res["per_cycle"].items():
        c = row["cpu_ms_per_cycle"]
        print(f"{args.scenario} {label:5s}: main-thread CPU per cycle median {c['median']:.2f} ms, p99 "
              f"{c['p99']:.2f} ms; frames in/out per cycle {row['frames_in_per_cycle']:.1f} / "
              f"{row['frames_out_per_cycle']:.1f}; interventions {row['interventions']}; rejected {row['rejected']}")
    if args.json:
        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
