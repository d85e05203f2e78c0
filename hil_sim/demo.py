"""``fsgw demo``, the embedded default: the scenario library closed-loop, the gateway and the simulator on
an in-process bus (no hardware, no root). Registered as an ``fsgw.commands`` entry point, so that the
gateway's command line does not import the simulator."""

from __future__ import annotations

import argparse
import importlib.util
import sys
import warnings
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="closed-loop demo: the scenario library, gateway + simulator in-process")
    p.add_argument("--plot", default="fsgw-demo-plots", help="directory for the plots (default ./fsgw-demo-plots)")
    p.add_argument("scenario", nargs="*", help="scenario names (default: the whole library)")
    p.set_defaults(func=run)


def _plotter():
    """hil_sim.plots.plot_run, or None (said on stderr) where matplotlib, the ``sim`` extra, is missing."""
    if importlib.util.find_spec("matplotlib") is None:
        print("fsgw demo: no plots (matplotlib is missing: pip install 'fsgw[sim]')", file=sys.stderr)
        return None
    from .plots import plot_run

    return plot_run


def run(args: argparse.Namespace) -> int:
    """Prints the results table, writes a plot per run; exit 1 on a collision or an unmet expectation."""
    warnings.filterwarnings("ignore")
    from .report import table
    from .runner import run_scenario
    from .scenario import library, load_scenario, unmet_expectations

    out = Path(args.plot)
    plot = _plotter()
    results, problems = [], []
    for name in args.scenario or library():
        sc = load_scenario(name)
        print(f"running {name} ({sc.duration:.0f} s simulated) ...", file=sys.stderr, flush=True)
        r = run_scenario(sc, record=True)
        results.append(r)
        if plot is not None:
            plot(r, sc.road(), out / f"{name}.png")
        problems += [f"{name}: {m}" for m in unmet_expectations(sc, r)]
    print(table(results))
    if plot is not None:
        print(f"\nplots written to {out.resolve()}/")
    for p in problems:
        print(f"expectation not met: {p}")
    return 1 if problems or any(r.collision for r in results) else 0
