"""``fsgw replay --html``: the replay reports as one self-contained HTML page (no scripts, no external
resources) that a person reads without the terminal: per log a summary, the interventions with time,
reason and time-to-react, and three plots over the log's time (the mode, the compute time per cycle of the
live gateway as its GatewayStatus recorded it and of the replay, against the budget, the adopted
trajectories' time-to-react)."""

from __future__ import annotations

import html
import math
from typing import Sequence

from .replay import ReplayReport, Series

MODE_COLOURS = {"NOMINAL": "#4caf50", "FAILSAFE": "#ff9800", "STANDSTILL": "#9e9e9e"}
INTERVENTION_COLOUR = "#d32f2f"
REPLAY_COLOUR, LIVE_COLOUR, BUDGET_COLOUR, TTR_COLOUR = "#1565c0", "#00897b", "#000", "#6a1b9a"
WIDTH, LEFT, RIGHT = 900, 70, 20          # plot size [px]: the y axis labels sit in LEFT
PANEL_H = 130
MAX_POINTS = 1500                         # a long log's polyline keeps each bucket's maximum (spikes stay)
CLIP_BUDGETS = 3.0                        # the cycle-time axis ends at this many budgets (above: marked)

STYLE = """body{font-family:sans-serif;margin:2em;max-width:960px}table{border-collapse:collapse;margin:1em 0}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}th{background:#eee}svg{display:block;margin:0.5em 0}
.legend span{display:inline-block;margin-right:1.2em}.sw{display:inline-block;width:12px;height:12px;
margin-right:4px;vertical-align:middle}"""


def render(reports: Sequence[ReplayReport]) -> str:
    """The page for ``reports`` (one section per log, fleet totals first)."""
    total_int = sum(len(r.interventions) for r in reports)
    total_h = sum(r.duration_s for r in reports) / 3600.0
    per_hour = f"{total_int / total_h:.1f}" if total_h > 0 else "n/a"
    head = (f"<h1>fsgw replay: {len(reports)} log(s)</h1><p>{total_int} interventions in "
            f"{total_h * 60:.1f} min of replayed driving ({per_hour} per hour).</p>")
    body = "".join(_section(i, r) for i, r in enumerate(reports))
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>fsgw replay report</title>"
            f"<style>{STYLE}</style></head><body>{head}{body}</body></html>\n")


def _section(i: int, r: ReplayReport) -> str:
    share = f"{100.0 * r.verified / r.verifications:.1f} %" if r.verifications else "n/a"
    same = ("yes" if r.commands_compared and not r.commands_differing else
            "no log commands to compare" if not r.commands_compared else f"no: {r.commands_differing} differ")
    rows = [("cycles", r.cycles), ("duration", f"{r.duration_s:.1f} s"), ("verified", f"{r.verified} of "
            f"{r.verifications} verifications ({share})"), ("interventions", len(r.interventions)),
            ("time in each mode", ", ".join(f"{m} {t:.1f} s" for m, t in sorted(r.time_in_mode_s.items()))),
            ("faults (cycles raised)", ", ".join(f"{f} {n}" for f, n in sorted(r.faults.items())) or "none"),
            ("inputs rejected", r.inputs_rejected), ("same commands as recorded", same)]
    summary = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows)
    t0 = r.series.t[0] if r.series.t else 0.0
    inter = "".join(f"<tr><td>{iv.t - t0:.2f}</td><td>{_num(iv.time_to_react, 2)}</td>"
                    f"<td>{html.escape(iv.reason)}</td></tr>" for iv in r.interventions)
    inter_table = (f"<table class='interventions'><tr><th>t from the start [s]</th><th>time-to-react [s]</th>"
                   f"<th>reason</th>"
                   f"</tr>{inter}</table>" if r.interventions else "<p>No interventions.</p>")
    return (f"<section id='log{i}'><h2>{html.escape(r.log)}</h2><table class='summary'>{summary}</table>"
            f"<h3>Interventions</h3>{inter_table}<h3>Timeline</h3>{_plots(r.series, r)}</section>")


def _num(x: float, digits: int) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "n/a"


# ------------------------------------------------------------------ plots (SVG)
class _Axis:
    """Time [s] from the log's first cycle to x pixels."""

    def __init__(self, t: Sequence[float]) -> None:
        self.t0 = t[0]
        self.span = max(t[-1] - t[0], 1e-9)

    def x(self, t: float) -> float:
        return LEFT + (WIDTH - LEFT - RIGHT) * (t - self.t0) / self.span


def _plots(s: Series, r: ReplayReport) -> str:
    if len(s.t) < 2:
        return "<p>Too few cycles to plot.</p>"
    ax = _Axis(s.t)
    marks = [iv.t for iv in r.interventions]
    return (_mode_panel(s, ax, marks) + _cycle_panel(s, ax, marks) + _ttr_panel(s, ax, marks)
            + _legend(_legend_items(s, marks)))


def _legend_items(s: Series, marks: list[float]) -> list[tuple[str, str]]:
    """(colour, name) of what the panels draw, and only that."""
    items = [(c, m) for m, c in MODE_COLOURS.items() if m in s.mode]
    items += [(INTERVENTION_COLOUR, "intervention")] if marks else []
    items += [(LIVE_COLOUR, "live gateway's compute time (GatewayStatus)")] if _has(s.live_cycle_ms) else []
    items += [(REPLAY_COLOUR, "wall time per replayed cycle (its budget is the work model's)")] \
        if _has(s.cycle_ms) else []
    items += [(BUDGET_COLOUR, "budget (dashed)")] if _has(s.budget_ms) else []
    items += [(TTR_COLOUR, "time-to-react")] if _has(s.time_to_react) else []
    return items


def _has(xs: Sequence[float]) -> bool:
    return any(math.isfinite(x) and x > 0 for x in xs)


def _svg(title: str, y_label: str, inner: str, ticks: str, ax: _Axis, marks: list[float], cls: str) -> str:
    marks_svg = "".join(f"<line x1='{ax.x(t):.1f}' x2='{ax.x(t):.1f}' y1='10' y2='{PANEL_H - 25}' "
                        f"stroke='{INTERVENTION_COLOUR}' stroke-width='1.5'><title>intervention at "
                        f"{t - ax.t0:.2f} s</title></line>" for t in marks)
    return (f"<svg class='{cls}' width='{WIDTH}' height='{PANEL_H}' role='img' aria-label='{html.escape(title)}'>"
            f"<text x='{LEFT}' y='9' font-size='11'>{html.escape(title)}</text>{inner}{marks_svg}"
            f"<line x1='{LEFT}' x2='{WIDTH - RIGHT}' y1='{PANEL_H - 25}' y2='{PANEL_H - 25}' stroke='#000'/>"
            f"{ticks}{_time_ticks(ax)}<text x='{(WIDTH + LEFT) / 2:.0f}' y='{PANEL_H - 2}' font-size='11' "
            f"text-anchor='middle'>time [s]</text><text x='12' y='{PANEL_H / 2:.0f}' font-size='11' "
            f"transform='rotate(-90 12 {PANEL_H / 2:.0f})' text-anchor='middle'>{html.escape(y_label)}</text></svg>")


def _time_ticks(ax: _Axis) -> str:
    step = _nice(ax.span / 8)
    out, t = [], 0.0
    while t <= ax.span + 1e-9:
        x = ax.x(ax.t0 + t)
        out.append(f"<line x1='{x:.1f}' x2='{x:.1f}' y1='{PANEL_H - 25}' y2='{PANEL_H - 21}' stroke='#000'/>"
                   f"<text x='{x:.1f}' y='{PANEL_H - 12}' font-size='10' text-anchor='middle'>{t:g}</text>")
        t += step
    return "".join(out)


def _nice(raw: float) -> float:
    """A round tick step near ``raw`` (1, 2 or 5 times a power of ten)."""
    if raw <= 0:
        return 1.0
    p = 10 ** math.floor(math.log10(raw))
    return next(m * p for m in (1, 2, 5, 10) if m * p >= raw)


def _y(v: float, top: float) -> float:
    """A value in [0, top] to y pixels of a panel's plot area (10 .. PANEL_H - 25)."""
    return PANEL_H - 25 - (PANEL_H - 35) * min(max(v / top, 0.0), 1.0)


def _y_ticks(top: float, digits: int) -> str:
    return "".join(f"<text x='{LEFT - 4}' y='{_y(v, top) + 3:.1f}' font-size='10' text-anchor='end'>"
                   f"{v:.{digits}f}</text><line x1='{LEFT}' x2='{WIDTH - RIGHT}' y1='{_y(v, top):.1f}' "
                   f"y2='{_y(v, top):.1f}' stroke='#eee'/>" for v in (0.0, top / 2, top))


def _mode_panel(s: Series, ax: _Axis, marks: list[float]) -> str:
    rects, start = [], 0
    for i in range(1, len(s.t) + 1):
        if i == len(s.t) or s.mode[i] != s.mode[start]:
            end = s.t[min(i, len(s.t) - 1)]
            x0, x1 = ax.x(s.t[start]), ax.x(end)
            rects.append(f"<rect class='mode' data-mode='{s.mode[start]}' x='{x0:.1f}' y='20' "
                         f"width='{max(x1 - x0, 0.5):.1f}' height='{PANEL_H - 50}' "
                         f"fill='{MODE_COLOURS.get(s.mode[start], '#000')}'><title>{s.mode[start]} "
                         f"{s.t[start] - ax.t0:.2f}-{end - ax.t0:.2f} s</title></rect>")
            start = i
    return _svg("mode of the command", "mode", "".join(rects), "", ax, marks, "modes")


def _buckets(t: Sequence[float], v: Sequence[float]) -> list[tuple[float, float]]:
    """(t, v) thinned to at most MAX_POINTS: each bucket's largest finite value."""
    pts = [(a, b) for a, b in zip(t, v) if math.isfinite(b)]
    if len(pts) <= MAX_POINTS:
        return pts
    k = math.ceil(len(pts) / MAX_POINTS)
    return [max(pts[i:i + k], key=lambda p: p[1]) for i in range(0, len(pts), k)]


def _cycle_panel(s: Series, ax: _Axis, marks: list[float]) -> str:
    budget = max((b for b in s.budget_ms if math.isfinite(b)), default=0.0)
    finite = sorted(c for c in [*s.cycle_ms, *s.live_cycle_ms] if math.isfinite(c))
    top = max(CLIP_BUDGETS * budget if budget > 0 else 0.0, finite[int(0.99 * (len(finite) - 1))] if finite else 1.0)
    top = _nice(top)
    y_budget = _y(budget, top)
    budget_line = (f"<line class='budget' x1='{LEFT}' x2='{WIDTH - RIGHT}' y1='{y_budget:.1f}' y2='{y_budget:.1f}' "
                   f"stroke='{BUDGET_COLOUR}' stroke-dasharray='5,4'/>" if budget > 0 else "")
    live, n_live = _trace(s.t, s.live_cycle_ms, top, ax, "live-cycle", LIVE_COLOUR)
    replayed, n_replayed = _trace(s.t, s.cycle_ms, top, ax, "cycle", REPLAY_COLOUR)
    title = f"compute time per cycle, live and replayed (axis to {top:g} ms; {n_live + n_replayed} above, marked)"
    return _svg(title, "compute [ms]", budget_line + live + replayed, _y_ticks(top, 0), ax, marks, "cycle-time")


def _trace(t: Sequence[float], v: Sequence[float], top: float, ax: _Axis, cls: str, colour: str) -> tuple[str, int]:
    """A polyline of ``v`` [ms] clipped at ``top`` (the points above it marked at the top), and how many are."""
    pts = _buckets(t, v)
    if not pts:
        return "", 0
    line = " ".join(f"{ax.x(a):.1f},{_y(b, top):.1f}" for a, b in pts)
    clipped = [(a, b) for a, b in pts if b > top]
    over = "".join(f"<path class='clipped' d='M{ax.x(a):.1f},10 l-4,6 h8 z' fill='{colour}'><title>{b:.1f} ms at "
                   f"{a - ax.t0:.2f} s (off the scale)</title></path>" for a, b in clipped)
    return f"<polyline class='{cls}' points='{line}' fill='none' stroke='{colour}' stroke-width='1'/>{over}", \
        len(clipped)


def _ttr_panel(s: Series, ax: _Axis, marks: list[float]) -> str:
    pts = _buckets(s.t, s.time_to_react)
    top = _nice(max((v for _, v in pts), default=1.0) or 1.0)
    dots = "".join(f"<circle class='ttr' cx='{ax.x(t):.1f}' cy='{_y(v, top):.1f}' r='1.6' fill='{TTR_COLOUR}'/>"
                   for t, v in pts)
    return _svg("time-to-react of each adopted trajectory", "time-to-react [s]", dots, _y_ticks(top, 1), ax,
                marks, "time-to-react")


def _legend(items: list[tuple[str, str]]) -> str:
    return "<p class='legend'>" + "".join(f"<span><i class='sw' style='background:{c}'></i>{html.escape(n)}</span>"
                                          for c, n in items) + "</p>"
