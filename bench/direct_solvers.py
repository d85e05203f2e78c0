"""Clarabel and PIQP called directly on the QPs our CheckedQP solved: the data (P, q, A, l, u) of every
solve is recorded during the benchmark's scenes with our answer's time and objective (warm-started as the
verifier runs it), and a sample is solved again, cold, by each library, with no modelling layer between.
"""

from __future__ import annotations

import time

import clarabel
import numpy as np
import piqp
import scipy.sparse as sp

from verifier.errors import SolverError


class ProblemRecorder:
    """Every solve of one CheckedQP: its data, and our time [ms] and objective (NaN when it failed)."""

    def __init__(self, qp) -> None:
        self.problems: list[dict] = []
        real = qp.solve

        def recorded():
            data = {"P": qp.P.copy(), "q": qp.q.copy(), "A": qp.A.copy(), "l": qp.l.copy(), "u": qp.u.copy()}
            t = time.perf_counter()
            try:
                res = real()
            except SolverError:
                self.problems.append({**data, "ms": (time.perf_counter() - t) * 1e3, "objective": np.nan})
                raise
            self.problems.append({**data, "ms": (time.perf_counter() - t) * 1e3, "objective": res.objective})
            return res

        qp.solve = recorded


def clarabel_solve(pr: dict) -> float:
    """The optimum's objective by Clarabel (NaN unless solved): l <= Az <= u as equality and two-sided rows."""
    A, l, u = pr["A"], pr["l"], pr["u"]
    eq = l == u
    up = ~eq & np.isfinite(u)
    lo = ~eq & np.isfinite(l)
    M = sp.vstack([A[eq], A[up], -A[lo]], format="csc")
    b = np.concatenate([u[eq], u[up], -l[lo]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(up.sum() + lo.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(sp.triu(pr["P"], format="csc"), pr["q"], M, b, cones, settings).solve()
    return float(sol.obj_val) if str(sol.status) == "Solved" else float("nan")


def piqp_solve(pr: dict) -> float:
    """The optimum's objective by PIQP (NaN unless solved): equality rows and two-sided inequality rows."""
    A, l, u = pr["A"], pr["l"], pr["u"]
    eq = l == u
    ineq = ~eq & (np.isfinite(l) | np.isfinite(u))      # rows free on both sides left out (PIQP warns of them)
    solver = piqp.SparseSolver()
    solver.settings.verbose = False
    solver.setup(sp.csc_matrix(pr["P"]), pr["q"], sp.csc_matrix(A[eq]), u[eq], sp.csc_matrix(A[ineq]),
                 l[ineq], u[ineq], None, None)
    status = solver.solve()
    return float(solver.result.info.primal_obj) if status == piqp.Status.PIQP_SOLVED else float("nan")


def compare(problems: list[dict], n: int, rng: np.random.Generator) -> dict:
    """Ours (as run), Clarabel and PIQP (cold) on a sample of n problems: times, solved counts, and the
    largest relative objective difference to Clarabel where both solved."""
    pick = sorted(rng.choice(len(problems), size=min(n, len(problems)), replace=False)) if problems else []
    sample = [problems[i] for i in pick]
    out = {"problems": len(sample), "ours": _side([p["ms"] for p in sample], [p["objective"] for p in sample])}
    for name, fn in (("clarabel", clarabel_solve), ("piqp", piqp_solve)):
        ms, obj = [], []
        for p in sample:
            t = time.perf_counter()
            obj.append(fn(p))
            ms.append((time.perf_counter() - t) * 1e3)
        out[name] = _side(ms, obj)
    ref = np.array(out["clarabel"]["objectives"])
    for name in ("ours", "piqp"):
        mine = np.array(out[name].pop("objectives"))
        both = np.isfinite(mine) & np.isfinite(ref)
        diff = np.abs(mine[both] - ref[both]) / np.maximum(np.abs(ref[both]), 1e-9)
        out[name]["max_rel_objective_diff_vs_clarabel"] = float(diff.max(initial=0.0))
        out[name]["unsolved_where_clarabel_solved"] = int(np.sum(~np.isfinite(mine) & np.isfinite(ref)))
    out["clarabel"].pop("objectives")
    return out


def _side(ms: list[float], obj: list[float]) -> dict:
    a = np.asarray(ms, dtype=float)
    return {"median_ms": float(np.median(a)) if a.size else None,
            "p99_ms": float(np.percentile(a, 99)) if a.size else None,
            "solved": int(np.sum(np.isfinite(obj))), "objectives": list(obj)}
