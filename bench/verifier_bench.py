"""Verifier benchmark: full verification time vs obstacle count, and our QPs vs two CVXPY references.

    python bench/verifier_bench.py [--json PATH] [--cycles N] [--ref-calls N]

    python bench/verifier_bench.py --recordings CLIPS.xml... [--recorded-cycles N]

Scenes: the curved 3-lane sample map, platoons of cars on all three lanes (random speeds and offsets), the
ego in the middle lane behind one of them with a car-following (IDM) planner; horizon 5 s, dt 0.1 s
(prediction over the 5 s intended trajectory plus a 5 s fail-safe). Two families (see ``episode``):
"mixed" (traffic beside and behind the ego, which may legally overtake it and cut in where rule 2 allows)
and "behind" (the ego at the tail of the traffic). Each row reports how many
longitudinal and lateral QPs a verification solved and whose answer each was (OSQP, our active-set polish,
ADMM, failed): most searches end in closed-form profiles and polishes from the last cycle's optimum, so
these rows say little about the QPs themselves.
Each episode is run online-style: the scene advances 0.1 s per cycle (every actor at constant speed) and
is verified again, as the gateway does, so warm starts carry from cycle to cycle. The eight rows (family x
obstacle count) take turns, one 20-cycle episode each, so a slow phase of the machine falls on all rows.
The JSON's "families" list: "qp-heavy", the verifications at 32 obstacles (both scene families) in which
both QPs ran, with their share of that row; and "recorded-us101" (``bench/recorded_family.py``): the replay
study's cycles on recorded traffic (``--recordings``; by default the repository's US-101 clip), real
obstacle counts.
The scenes' QPs as solved (their P, q, A, l, u, ``bench/direct_solvers.py``): ours as run, warm-started,
against Clarabel and PIQP called directly, cold, on a sample (the JSON's "qp").
QP references (on the QP problems recorded during the same run): (i) CVXPY + ECOS rebuilt per call (the
paper's tool chain), (ii) CVXPY with parameters (DPP), built once, solved with Clarabel.
Times are medians / p99 / max of one run on this machine (noisy: compare ratios within a run), wall time
and the verifying thread's CPU time beside it. A stall
probe (``bench/stall_probe.py``) runs beside the scenes: the table also counts the verifications that
overlapped a stall of the machine and gives the p99 of the others, to tell the host's stalls from our tail
(the p99 column, the one the targets are about, counts every verification).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the gateway runs (gateway/__init__.py)

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from verifier import (EgoState, ObjClass, Obstacle, Scene, Trajectory, Verifier, load_road_map,  # noqa: E402
                      sample_map_path)
from bench.qp_tally import VerificationMeter  # noqa: E402
from bench.stall_probe import StallProbe, overlaps  # noqa: E402
from verifier.errors import SolverError  # noqa: E402


RECORDING = Path(__file__).resolve().parents[1] / "tests" / "data" / "commonroad" / "USA_US101-8_1_T-1.xml"


def lane_traj(lane, s0, v0, accel, duration=5.0, dt=0.1, t0=0.0):
    n = int(round(duration / dt)) + 1
    t = dt * np.arange(n)
    v = np.clip(v0 + accel * t, 0.0, lane.speed_limit)
    a = np.where((v > 0) & (v < lane.speed_limit), accel, 0.0)
    s = s0 + np.r_[0.0, np.cumsum(0.5 * (v[:-1] + v[1:]) * dt)]
    x, y = lane.frame.to_cartesian(s, np.zeros(n))
    return Trajectory(t0, dt, x, y, lane.frame.heading_at(s), v, a, lane.frame.curvature_at(s))


def idm_traj(lane, s0, v0, leaders, t0, duration=5.0, dt=0.1):
    """The intended trajectory of a car-following planner (IDM: 1.5 s headway, 2 m gap, a 1.5, b 2)
    behind the nearest leader in its lane, whose motion it predicts at constant speed."""
    n = int(round(duration / dt)) + 1
    s, v = [s0], [v0]
    acc = []
    v_des = lane.speed_limit
    for k in range(n - 1):
        t = k * dt
        gaps = [(ls + lv * t - s[-1], lv) for ls, lv in leaders if ls + lv * t > s[-1]]
        a = 1.5 * (1 - (v[-1] / v_des) ** 4)
        if gaps:
            gap, lv = min(gaps)
            gap = max(gap - 4.5, 0.1)
            s_star = 2.0 + v[-1] * 1.5 + v[-1] * (v[-1] - lv) / (2 * np.sqrt(1.5 * 2.0))
            a -= 1.5 * (max(s_star, 0.0) / gap) ** 2
        a = float(np.clip(a, -6.0, 1.5))
        if v[-1] + a * dt < 0:
            a = -v[-1] / dt
        acc.append(a)
        s.append(s[-1] + v[-1] * dt + 0.5 * a * dt * dt)
        v.append(v[-1] + a * dt)
    acc.append(acc[-1] if acc else 0.0)
    s, v = np.array(s), np.array(v)
    x, y = lane.frame.to_cartesian(s, np.zeros(n))
    return Trajectory(t0, dt, x, y, lane.frame.heading_at(s), v, np.array(acc), lane.frame.curvature_at(s))


def episode(road, n_obs, rng, cycles, family="mixed"):
    """Scenes of one episode: n_obs cars in platoons on the three lanes (each lane at one speed, gaps of a
    1.5 s headway or more), the ego in the middle lane between two of them; its intended trajectory comes
    from a car-following planner (a nominal planner, not an adversary).

    ``family`` "mixed": the ego somewhere in the first third of its lane's platoon, with traffic beside and
    behind it on the other lanes. "behind": the ego at the tail of all traffic, no faster than the other
    lanes, so that no car may legally overtake it and cut in. How many QPs each verification solves is in
    the rows (most searches end in closed-form profiles and polishes).
    """
    lanes = [road.lanes[k] for k in ("lane0", "lane1", "lane2")]
    ego_lane = lanes[1]
    per_lane = [n_obs // 3 + (1 if i < n_obs % 3 else 0) for i in range(3)]
    cars = []
    s_ego, v_ego = None, None
    behind = family == "behind"
    speeds = {}
    for ln, n in zip(lanes, per_lane):
        n_slots = n + (1 if ln is ego_lane else 0)
        spacing = (ln.length - 20.0) / max(n_slots, 1)
        speeds[ln.id] = float(
            min(ln.speed_limit * rng.uniform(0.5, 0.9), max((spacing - 5.0) / 1.6, 2.0)))
    v_ego_lane = speeds[ego_lane.id]
    for ln, n in zip(lanes, per_lane):
        n_slots = n + (1 if ln is ego_lane else 0)
        v = speeds[ln.id]
        if behind:
            v = max(v, v_ego_lane) if ln is not ego_lane else v
            start = 0.0 if ln is ego_lane else 25.0 + float(rng.uniform(0.0, 15.0))
            spacing = (ln.length - 20.0 - start) / max(n_slots, 1)
            slots = [start + j * spacing for j in range(n_slots)]
        else:
            spacing = (ln.length - 20.0) / max(n_slots, 1)
            offset = float(rng.uniform(0, spacing))
            slots = [(offset + j * spacing) % (ln.length - 20.0) for j in range(n_slots)]
        if ln is ego_lane:
            slots_sorted = sorted(slots)
            pick = 0 if behind else int(rng.integers(max(1, n_slots // 3)))   # mixed: the first third
            s_ego = slots_sorted[pick] + (5.0 if behind else 0.0)
            v_ego = v
            slots = [q for q in slots if q != slots_sorted[pick]]
        for q in slots:
            cars.append((ln, q, v))
    out = []
    s_now, v_now = s_ego, v_ego
    for c in range(cycles):
        t = 0.1 * c
        leaders = [(s + v * t, v) for ln, s, v in cars if ln is ego_lane]
        intended = idm_traj(ego_lane, s_now, v_now, leaders, t)
        s_now = float(s_now + intended.v[0] * 0.1 + 0.5 * intended.a[0] * 0.01)
        v_now = float(max(intended.v[0] + intended.a[0] * 0.1, 0.0))
        obs = []
        for i, (ln, s, v) in enumerate(cars):
            sc = min(s + v * t, ln.length - 1)
            x, y = ln.frame.to_cartesian(sc, 0.0)
            obs.append(Obstacle(i, ObjClass.CAR, t, float(x), float(y), float(ln.frame.heading_at(sc)), v, 4.5, 1.9))
        ego = intended
        out.append(Scene(EgoState(t, float(ego.x[0]), float(ego.y[0]), float(ego.yaw[0]), float(ego.v[0])),
                         tuple(obs), intended))
    return out


QP_HEAVY_OBSTACLES = 32


def qp_heavy(rows: list[dict]) -> dict:
    """The "qp-heavy" family: the verifications at QP_HEAVY_OBSTACLES obstacles (both scene families) in
    which both the longitudinal and the lateral QP ran, with the share of that row's verifications they are."""
    picked = [(c, ok, lo, la, (w[1] - w[0]) * 1e3, ans) for r in rows
              for c, ok, lo, la, w, ans in zip(r["cpu"], r["ok"], r["lon"], r["lat"], r["wins"], r["ans"])
              if lo >= 1 and la >= 1]
    total = sum(len(r["cpu"]) for r in rows)
    st, wall = stats([p[0] for p in picked]), stats([p[4] for p in picked])
    return {"name": "qp-heavy", "obstacles": QP_HEAVY_OBSTACLES, "runs": len(picked),
            "share_of_verifications": len(picked) / max(total, 1),
            "cpu_median_ms": st["median"], "cpu_p99_ms": st["p99"], "wall_median_ms": wall["median"],
            "wall_p99_ms": wall["p99"], "verified": int(sum(p[1] for p in picked)),
            "lon_qps_per_verification": float(np.mean([p[2] for p in picked])) if picked else float("nan"),
            "lat_qps_per_verification": float(np.mean([p[3] for p in picked])) if picked else float("nan"),
            "qps_answered_by": dict(sum((p[5] for p in picked), Counter()))}


def _print_families(families: list[dict]) -> None:
    print(f"\n{'family':<16} {'runs':>5} {'obstacles':>9} {'cpu med':>8} {'cpu p99':>8} {'wall med':>9} "
          f"{'wall p99':>9} {'verified':>9} {'lon QPs':>8} {'lat QPs':>8}")
    for f in families:
        print(f"{f['name']:<16} {f['runs']:>5} {f['obstacles']:>9.0f} {f['cpu_median_ms']:>8.2f} "
              f"{f['cpu_p99_ms']:>8.2f} {f['wall_median_ms']:>9.2f} {f['wall_p99_ms']:>9.2f} {f['verified']:>9} "
              f"{f['lon_qps_per_verification']:>8.2f} {f['lat_qps_per_verification']:>8.2f}  {f['qps_answered_by']}")


def _print_direct(direct: dict) -> None:
    print("\nthe scenes' QPs (data as solved, ours warm as run; the libraries cold, called directly)")
    print(f"{'QP':<4} {'solver':<9} {'problems':>8} {'median ms':>10} {'p99 ms':>8} {'solved':>7} {'unsolved*':>9} "
          f"{'max rel obj diff*':>17}   (*: against Clarabel)")
    for qp, rows in direct.items():
        for name in ("ours", "clarabel", "piqp"):
            r = rows[name]
            print(f"{qp:<4} {name:<9} {rows['problems']:>8} {r['median_ms'] or 0:>10.3f} {r['p99_ms'] or 0:>8.3f} "
                  f"{r['solved']:>7} {r.get('unsolved_where_clarabel_solved', ''):>9} "
                  f"{r.get('max_rel_objective_diff_vs_clarabel', float('nan')):>17.2e}")


def stats(ms):
    a = np.asarray(ms, dtype=float)
    if a.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(np.max(a))}


def _outside_stalls(stalls: list[tuple[float, float]], wins: list[tuple[float, float]], ms) -> tuple[int, float]:
    """How many timed calls overlapped a probe stall, and the p99 of the others (the machine's stalls apart
    from our tail)."""
    hit = np.array(overlaps(stalls, wins), dtype=bool)
    return int(hit.sum()), stats(np.asarray(ms, dtype=float)[~hit])["p99"]


def _stall_report(stalls: list[tuple[float, float]], rows: list[dict], accs: list[dict]) -> None:
    """Print and store, per scene row, the verifications that overlapped a probe stall and the p99 of the
    others."""
    ms = sorted((d * 1e3 for _, d in stalls), reverse=True)
    print(f"\nstall probe (another process): {len(ms)} wake-ups > 5 ms late during the scenes, max "
          f"{ms[0] if ms else 0.0:.1f} ms")
    print(f"{'family':>7} {'obstacles':>9} {'p99 ms':>8} {'overlapping a stall':>20} {'p99 of the others':>18}")
    for row, r in zip(rows, accs):
        hit, clean = _outside_stalls(stalls, r["wins"], r["stages"]["total"])
        row["stalled_runs"] = hit
        row["p99_ms_outside_stalls"] = clean
        print(f"{row['family']:>7} {row['obstacles']:>9} {row['p99_ms']:>8.2f} {hit:>20} {clean:>18.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--cycles", type=int, default=200, help="verifications per obstacle count")
    ap.add_argument("--ref-calls", type=int, default=150,
                    help="QP problems re-solved with each reference (p99 of 60 would be nearly their max)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-probe", action="store_true", help="do not run the stall probe beside the scenes")
    ap.add_argument("--recordings", type=Path, nargs="+", default=[RECORDING],
                    help="CommonRoad files of the recorded-us101 family (e.g. the NGSIM US-101 clips)")
    ap.add_argument("--recorded-cycles", type=int, default=200, help="verifications of the recorded-us101 family")
    args = ap.parse_args(argv)
    # the bench extra's solvers and the commonroad extra's reader: only the benchmark run needs them
    from bench.direct_solvers import ProblemRecorder, compare
    from bench.recorded_family import recorded_family
    road = load_road_map(sample_map_path("curved_3lane"))
    verifier = Verifier(road)
    rng = np.random.default_rng(args.seed)
    # record the QP problems the verifier solves (arguments only; timing is re-measured below)
    lon_calls, lat_calls = [], []
    lon_solve, lat_solve = verifier.planner.lon.solve, verifier.planner.lat.solve

    def rec_lon(*a, **k):
        lon_calls.append((tuple(np.copy(x) if isinstance(x, np.ndarray) else x for x in a), dict(k)))
        return lon_solve(*a, **k)

    def rec_lat(*a, **k):
        lat_calls.append((tuple(np.copy(x) if isinstance(x, np.ndarray) else x for x in a), dict(k)))
        return lat_solve(*a, **k)

    verifier.planner.lon.solve = rec_lon
    verifier.planner.lat.solve = rec_lat
    # warm-up: frames, lane tables, corridors, QP set-up (once per map, not per cycle; as the gateway does)
    t = time.perf_counter()
    verifier.prepare()
    for sc in episode(road, 4, rng, 3):
        verifier.verify(sc)
    setup_ms = (time.perf_counter() - t) * 1e3
    scenes_out = []
    print(f"set-up (frames, lane tables, QPs) {setup_ms:.0f} ms")
    probe = None if args.no_probe else StallProbe().start()
    rows = [(family, n_obs) for family in ("mixed", "behind") for n_obs in (1, 8, 32, 64)]
    per_episode = 20
    # per row: stage times (with "total"), each verification's (start, end) [monotonic s], verdict counts
    # and per verification its verdict, CPU time, QP counts and answers ("ok", "cpu", "lon", "lat", "ans")
    acc = {row: {"stages": {}, "wins": [], "verified": 0, "ok": [], "ans": [], "full": 0, "fallback": 0, "cpu": [],
                 "lon": [], "lat": [], "answered": Counter()} for row in rows}
    meter = VerificationMeter(verifier)
    recorders = {"lon": ProblemRecorder(verifier.planner.lon.qp), "lat": ProblemRecorder(verifier.planner.lat.qp)}
    # the rows take turns, an episode each, so that a slow phase of this machine hits them all alike
    for _ in range(max(1, args.cycles // per_episode)):
        for family, n_obs in rows:
            r = acc[(family, n_obs)]
            for sc in episode(road, n_obs, rng, per_episode, family):
                m = meter.verify(sc)
                v = m.verdict
                r["cpu"].append(m.cpu_ms)
                r["wins"].append(m.wall)
                for k, n in m.qps.items():
                    r[k].append(n)
                r["answered"].update(m.answered)
                r["ans"].append(m.answered)
                for key, val in v.timings_ms.items():
                    r["stages"].setdefault(key, []).append(val)
                r["verified"] += v.verified
                r["ok"].append(bool(v.verified))
                r["full"] += v.verified and v.failsafe_start_index == len(sc.intended) - 1
                r["fallback"] += v.verified and not v.failsafe.qp_optimal
    for family, n_obs in rows:
        r = acc[(family, n_obs)]
        if n_obs == rows[0][1]:
            print(f"\nscene family {family!r}")
            print(f"{'obstacles':>9} {'median ms':>10} {'p99 ms':>8} {'max ms':>8} {'cpu med':>8} {'cpu p99':>8} "
                  f"{'verified':>9} {'full':>6} {'fallback':>9} {'lon QPs':>8} {'lat QPs':>8}  stage medians (ms)")
        s = stats(r["stages"]["total"])
        c = stats(r["cpu"])
        lon_q, lat_q = float(np.mean(r["lon"])), float(np.mean(r["lat"]))
        stage_txt = " ".join(f"{k}={np.median(x):.2f}" for k, x in r["stages"].items() if k != "total")
        print(f"{n_obs:>9} {s['median']:>10.2f} {s['p99']:>8.2f} {s['max']:>8.2f} {c['median']:>8.2f} {c['p99']:>8.2f} "
              f"{r['verified']:>9} {r['full']:>6} {r['fallback']:>9} {lon_q:>8.2f} {lat_q:>8.2f}  {stage_txt}")
        scenes_out.append({"family": family, "obstacles": n_obs, "median_ms": s["median"], "p99_ms": s["p99"],
                           "max_ms": s["max"], "cpu_median_ms": c["median"], "cpu_p99_ms": c["p99"],
                           "runs": len(r["wins"]), "verified": r["verified"],
                           "verified_in_full": r["full"], "fallback_profiles": r["fallback"],
                           "lon_qps_per_verification": lon_q, "lat_qps_per_verification": lat_q,
                           "qps_answered_by": dict(r["answered"]),
                           "stage_median_ms": {k: float(np.median(x)) for k, x in r["stages"].items()}})
        if n_obs == rows[-1][1]:
            fam = [x for x in scenes_out if x["family"] == family]
            print(f"median time 64 vs 1 obstacle: x{fam[-1]['median_ms'] / fam[0]['median_ms']:.2f}")
    if probe is not None:
        _stall_report(probe.stop(), scenes_out, [acc[row] for row in rows])
    families = [qp_heavy([acc[row] for row in rows if row[1] == QP_HEAVY_OBSTACLES]),
                recorded_family(args.recordings, args.recorded_cycles)]
    _print_families(families)
    direct = {k: compare(r.problems, args.ref_calls, np.random.default_rng(11)) for k, r in recorders.items()}
    _print_direct(direct)

    # ------------------------------------------------------------------ QP references
    from bench.reference_qps import LatDPP, LonDPP, lat_rebuilt, lon_rebuilt
    from verifier.lateral import LateralQP
    from verifier.longitudinal import LongitudinalQP

    p = verifier.params
    sel = np.random.default_rng(7)

    def pick(calls, n):
        idx = sel.choice(len(calls), size=min(n, len(calls)), replace=False)
        return [calls[i] for i in sorted(idx)]

    lon_sample = pick(lon_calls, args.ref_calls)
    lat_sample = pick(lat_calls, args.ref_calls)
    print(f"\nQP problems recorded: {len(lon_calls)} longitudinal, {len(lat_calls)} lateral; "
          f"re-solving {len(lon_sample)} + {len(lat_sample)} with each solver")

    qwins: dict[str, list[tuple[float, float]]] = {}   # per solver row: each call's (start, end), monotonic

    def ours(name, qp_cls, calls):
        qp = qp_cls(p)
        ms, obj, wins = [], [], []
        for a, k in calls:
            w0, t = time.monotonic(), time.perf_counter()
            try:
                r = qp.solve(*a, **k)
                obj.append(r.objective)
            except SolverError:
                obj.append(float("nan"))
            ms.append((time.perf_counter() - t) * 1e3)
            wins.append((w0, time.monotonic()))
        qwins[name] = wins
        return ms, obj

    def timed(name, fn, calls):
        ms, obj, wins = [], [], []
        for c in calls:
            w0, t = time.monotonic(), time.perf_counter()
            obj.append(fn(c))
            ms.append((time.perf_counter() - t) * 1e3)
            wins.append((w0, time.monotonic()))
        qwins[name] = wins
        return ms, obj

    qprobe = None if args.no_probe else StallProbe().start()

    lon_ms, lon_obj = ours("ours OSQP lon", LongitudinalQP, lon_sample)
    lat_ms, lat_obj = ours("ours OSQP lat", LateralQP, lat_sample)
    rl_ms, rl_obj = timed("(i) CVXPY+ECOS rebuilt lon", lambda c: lon_rebuilt(p, c), lon_sample)
    ra_ms, ra_obj = timed("(i) CVXPY+ECOS rebuilt lat", lambda c: lat_rebuilt(p, c), lat_sample)
    dl = LonDPP(p)
    da = LatDPP(p)
    dl.solve(lon_sample[0])
    da.solve(lat_sample[0])
    dl_ms, dl_obj = timed("(ii) CVXPY DPP+Clarabel lon", dl.solve, lon_sample)
    da_ms, da_obj = timed("(ii) CVXPY DPP+Clarabel lat", da.solve, lat_sample)
    qstalls = qprobe.stop() if qprobe is not None else None

    def rel(a, b):
        a, b = np.asarray(a), np.asarray(b)
        ok = np.isfinite(a) & np.isfinite(b)
        return np.abs(a[ok] - b[ok]) / np.maximum(np.abs(b[ok]), 1e-9), int(np.sum(ok))

    d1, n1 = rel(lon_obj, dl_obj)
    d2, n2 = rel(lat_obj, da_obj)
    fail_lon = int(np.sum(~np.isfinite(lon_obj) & np.isfinite(dl_obj)))
    fail_lat = int(np.sum(~np.isfinite(lat_obj) & np.isfinite(da_obj)))
    rows = [("ours OSQP lon", lon_ms), ("(i) CVXPY+ECOS rebuilt lon", rl_ms), ("(ii) CVXPY DPP+Clarabel lon", dl_ms),
            ("ours OSQP lat", lat_ms), ("(i) CVXPY+ECOS rebuilt lat", ra_ms), ("(ii) CVXPY DPP+Clarabel lat", da_ms)]
    clean_p99 = {}
    print(f"\n{'solver':<30} {'median ms':>10} {'p99 ms':>8} {'max ms':>8}"
          + ("  p99 outside stalls (calls in one)" if qstalls is not None else ""))
    for name, ms in rows:
        s = stats(ms)
        extra = ""
        if qstalls is not None:
            hit, clean_p99[name] = _outside_stalls(qstalls, qwins[name], ms)
            extra = f"  {clean_p99[name]:>8.3f} ({hit})"
        print(f"{name:<30} {s['median']:>10.3f} {s['p99']:>8.3f} {s['max']:>8.3f}{extra}")
    lon_speed = float(np.median(rl_ms) / np.median(lon_ms))
    lat_speed = float(np.median(ra_ms) / np.median(lat_ms))
    max_rel = float(max(d1.max(initial=0.0), d2.max(initial=0.0)))
    print(f"\nspeed-up vs (i): lon x{lon_speed:.1f}, lat x{lat_speed:.1f}; max relative objective difference vs (ii) "
          f"{max_rel:.2e} over {n1} + {n2} problems both solved; OSQP did not converge within its budget on "
          f"{fail_lon} lon and {fail_lat} lat problems that Clarabel solved")
    result = {
        "scenes": scenes_out,
        "families": families,
        "qp": direct,
        "setup_ms": setup_ms,
        "qp_reference": {
            "lon_speedup": lon_speed, "lat_speedup": lat_speed, "max_rel_objective_diff": max_rel,
            "lon_ms": {k: v for k, v in stats(lon_ms).items() if k != "max"},
            "lat_ms": {k: v for k, v in stats(lat_ms).items() if k != "max"},
            "rebuilt_lon_ms": {k: v for k, v in stats(rl_ms).items() if k != "max"},
            "rebuilt_lat_ms": {k: v for k, v in stats(ra_ms).items() if k != "max"},
            "dpp_lon_ms": {k: v for k, v in stats(dl_ms).items() if k != "max"},
            "dpp_lat_ms": {k: v for k, v in stats(da_ms).items() if k != "max"},
            "problems": {"lon": len(lon_sample), "lat": len(lat_sample)},
            "osqp_not_converged": {"lon": fail_lon, "lat": fail_lat},
            "p99_ms_outside_stalls": clean_p99,
        },
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
