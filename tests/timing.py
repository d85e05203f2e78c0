"""Parameters for tests whose assertions are about the method's outcome, not about its speed."""

from __future__ import annotations

import dataclasses

from verifier import Params


def unhurried(p: Params | None = None) -> Params:
    """``p`` (default: the defaults) with QP time limits far above any solve in the tests: an outcome must
    not depend on this machine's load (under load a 5 ms limit can cut a QP that converges in 1 ms at rest,
    and the search then returns another safe fail-safe: 1-3 in 60 runs of the paper's cut-in experiment
    braked, with two CPU hogs beside). Timing is bench/verifier_bench.py's and the gateway tests' business."""
    p = p or Params()
    return dataclasses.replace(p, solver=dataclasses.replace(
        p.solver, osqp_time_limit=0.25, osqp_time_limit_brake=0.25))
