"""chart.png: one panel per measure, error (log) against cost (log), one colour per water method or
smoke integrator, one marker per scene, each scene's shipped default a large star (its draft level a
ring, its accurate level, where charted, a ringed square), the auto level's rungs (ladder.py) where
their expected error and cost are known, grey diamonds joined up the ladder (its start rung ringed),
its Pareto front a dashed line, each
series' noise floor (where a measure has one) a dotted line, failed points a red cross on the
panel's top edge and a count in its corner. An error of exactly 0 (a
conserved count) is drawn on the floor."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

from .ladder import start_rung
from .table import MEASURES, noise_floors
from .targets import TARGETS

ZERO = 1e-17  # where an exact 0 is drawn on a log axis
COLOURS = {"paper": "#1f77b4", "pbf": "#ff7f0e", "extrapolated": "#2ca02c", "midpoint": "#d62728", "fire": "#9467bd",
           "rings": "#8c564b"}
LEVEL_MARKERS = {"draft": "o", "accurate": "s"}  # the Quality levels charted as points of their own (plan.py)
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h", "<", ">", "p")


def series(row: dict) -> str:
    """The colour a row is drawn in: its water method, its smoke integrator (a lone vortex ring's own
    step: "rings"), or fire's (midpoint) step."""
    return row["method"] or row["integrator"] or "fire"


def draw(rows: list[dict], orders: dict, path, note: str = "", ladders: dict | None = None) -> None:
    """chart.png at `path`; `ladders`: each scene's auto ladder (ladder.chart_ladders)."""
    measures = [m for m in MEASURES if any(r["measure"] == m.name for r in rows)]
    cols = min(len(measures), 3) or 1
    nrows = math.ceil((len(measures) + 1) / cols)  # one cell more: the legend
    fig = Figure(figsize=(5.6 * cols, 4.4 * nrows + 0.8), layout="constrained")
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    scenes = sorted({r["scene"] for r in rows})
    marker = {s: MARKERS[k % len(MARKERS)] for k, s in enumerate(scenes)}
    floors = noise_floors(rows)
    for ax, m in zip(axes, measures):
        _panel(ax, m, [r for r in rows if r["measure"] == m.name], marker, floors, orders)
        for scene, ladder in (ladders or {}).items():
            if scene in TARGETS and TARGETS[scene].measure == m.name:
                _rungs(ax, ladder)
    for ax in axes[len(measures):]:
        ax.axis("off")
    _legend(axes[len(measures)], rows, marker)
    fig.suptitle("flowsim: error against cost, per measure", fontsize=14)
    if note:
        fig.text(0.5, -0.005, note, ha="center", va="top", fontsize=9, wrap=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")


def _panel(ax, m, rows, marker, floors, orders) -> None:
    ok = [r for r in rows if not r["status"] and math.isfinite(r["error"]) and math.isfinite(r["cost"])]
    for r in ok:
        y = max(r["error"], ZERO)
        if r["default"]:
            ax.scatter(r["cost"], y, marker="*", s=320, c=COLOURS[series(r)], edgecolors="black", linewidths=1.0, zorder=5)
        elif r["study"] in LEVEL_MARKERS:  # the Quality control's draft and accurate levels: ringed points
            ax.scatter(r["cost"], y, marker=LEVEL_MARKERS[r["study"]], s=110, facecolors="none",
                       edgecolors=COLOURS[series(r)], linewidths=1.6, zorder=5)
        elif r["study"] == "noise":
            ax.scatter(r["cost"], y, marker=marker[r["scene"]], s=40, facecolors="none", edgecolors="grey", zorder=3)
        else:
            ax.scatter(r["cost"], y, marker=marker[r["scene"]], s=34, c=COLOURS[series(r)], alpha=0.85,
                       edgecolors="none", zorder=4)
    for scene in sorted({r["scene"] for r in ok}):
        front = sorted((r["cost"], max(r["error"], ZERO)) for r in ok if r["pareto"] and r["scene"] == scene)
        if len(front) > 1:
            xs, ys = zip(*front)
            ax.step(xs, ys, where="post", color="black", linestyle="--", linewidth=1.0, zorder=2)
    for floor in floors:
        if floor["measure"] == m.name:
            ax.axhline(max(floor["error"], ZERO), color=COLOURS[series(floor)], linestyle=":", linewidth=1.2, zorder=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    _span_a_decade(ax)
    if any(r["error"] == 0 for r in ok):
        ax.text(0.02, 0.03, f"0 (exact) drawn at {ZERO:g}", transform=ax.transAxes, fontsize=8, color="dimgrey")
    failed = [r for r in rows if r["status"]]
    shown = [r for r in failed if math.isfinite(r.get("cost", math.nan))]
    if shown:
        top = ax.get_ylim()[1]
        ax.scatter([r["cost"] for r in shown], [top] * len(shown), marker="x", c="red", s=50, clip_on=False, zorder=6)
    if failed:
        counts = {}
        for r in failed:
            counts[series(r)] = counts.get(series(r), 0) + 1
        ax.text(0.02, 0.97, "failed: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())),
                transform=ax.transAxes, va="top", fontsize=8, color="red")
    if m.name == "self-convergence" and orders:
        lines = [f"{scene} {method}: order {_order(o.get('dt'))} in dt, {_order(o.get('h'))} in h"
                 for (scene, method), o in sorted(orders.items())]
        ax.text(0.98, 0.97, "\n".join(lines), transform=ax.transAxes, ha="right", va="top", fontsize=7.5,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "lightgrey"})
    ax.set_title(f"{m.model}: {m.name}\nagainst {m.against}", fontsize=10)
    ax.set_ylabel(m.unit, fontsize=9)
    ax.set_xlabel("cost: s on one core per simulated s", fontsize=9)
    ax.grid(True, which="major", alpha=0.3)


def _rungs(ax, ladder) -> None:
    """The rungs with an expected error and cost, cheapest first, joined; the start rung ringed."""
    known = [r for r in ladder if r.error is not None and r.cost is not None]
    if not known:
        return
    xs = [r.cost for r in known]
    ys = [max(r.error, ZERO) for r in known]
    ax.plot(xs, ys, color="grey", linewidth=0.9, marker="d", markersize=6, markerfacecolor="lightgrey",
            markeredgecolor="dimgrey", zorder=3)
    start = ladder[start_rung(ladder)]
    if start.error is not None and start.cost is not None:
        ax.scatter(start.cost, max(start.error, ZERO), marker="o", s=220, facecolors="none", edgecolors="dimgrey",
                   linewidths=1.4, linestyle="--", zorder=3)


def _span_a_decade(ax) -> None:
    """At least one decade on each axis, labelled at 1, 2 and 5 times its powers of ten where it
    spans under three decades, else at the powers alone (matplotlib labels every minor tick of a
    narrow log axis, and they run into each other)."""
    for get, set_, axis in ((ax.get_xlim, ax.set_xlim, ax.xaxis), (ax.get_ylim, ax.set_ylim, ax.yaxis)):
        lo, hi = get()
        if hi / lo < 10:
            mid = math.sqrt(lo * hi)
            lo, hi = mid / math.sqrt(10), mid * math.sqrt(10)
            set_(lo, hi)
        subs = (1.0, 2.0, 5.0) if hi / lo < 1e3 else (1.0,)
        axis.set_major_locator(LogLocator(base=10, subs=subs))
        axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
        axis.set_minor_formatter(NullFormatter())


def _order(p) -> str:
    return "-" if p is None or not np.isfinite(p) else f"{p:.2f}"


def _legend(ax, rows, marker) -> None:
    ax.axis("off")
    present = sorted({series(r) for r in rows}, key=list(COLOURS).index)
    handles = [Line2D([], [], linestyle="none", marker="o", color=COLOURS[s], label=s) for s in present]
    handles += [Line2D([], [], linestyle="none", marker=marker[s], color="black", label=s) for s in marker]
    handles += [
        Line2D([], [], linestyle="none", marker="*", markersize=15, markerfacecolor="white", markeredgecolor="black",
               label="the scene's shipped default"),
        *(Line2D([], [], linestyle="none", marker=m, markersize=10, markerfacecolor="none", markeredgecolor="black",
                 markeredgewidth=1.6, label=f"its {level} quality level") for level, m in LEVEL_MARKERS.items()),
        Line2D([], [], color="grey", marker="d", markerfacecolor="lightgrey", markeredgecolor="dimgrey",
               label="auto level's rungs, expected (its start ringed)"),
        Line2D([], [], color="black", linestyle="--", label="Pareto front (per scene)"),
        Line2D([], [], linestyle="none", marker="o", markerfacecolor="none", markeredgecolor="grey",
               label="fine run's twin, other seed"),
        Line2D([], [], color="grey", linestyle=":", label="noise floor: that twin's error (series' colour)"),
        Line2D([], [], linestyle="none", marker="x", color="red", label="failed (blew up or raised), at its cost until then"),
    ]
    ax.legend(handles=handles, loc="center", fontsize=9, ncol=2, frameon=False,
              title="colour: method / integrator; marker: scene", title_fontsize=9)
