"""What a map's runs say: the measured boundary against the derived bounds, the CSV and the PNG."""

from __future__ import annotations

import csv
import math
import textwrap
from collections import Counter
from pathlib import Path

import numpy as np

from flowsim_core import ENERGY_FACTOR
from flowsim_core import stability_cases as cases

from .maps import MapSpec

# one colour per class, in stability_cases.CLASSES' order (stable, drifted, penetrated, lost, blown
# up), then a point whose case raised
COLOURS = dict(zip((*cases.CLASSES, "error"), ("#4daf4a", "#ffd92f", "#984ea3", "#ff7f00", "#e41a1c", "#999999")))
LINE_STYLES = ("-", "--", ":", "-.")
FIRST_COLUMNS = ("map", "class")


def row_class(row: dict) -> str:
    """A run's class; "error" for a point whose case raised (sweep.evaluate's row)."""
    return row.get("class", "error")


def boundary(spec: MapSpec, rows: list[dict]) -> list[dict]:
    """Per row y (its runs by increasing x): the first non-stable x, its class, the last stable x
    below it, and the row's derived bounds by name (x positions)."""
    per_row = []
    for y in spec.y.values:
        runs = sorted((r for r in rows if r[spec.y.arg] == y), key=lambda r: r[spec.x.arg])
        first = next((r for r in runs if row_class(r) != cases.STABLE), None)
        below = [r for r in runs if first is None or r[spec.x.arg] < first[spec.x.arg]]
        ok = [r[spec.x.arg] for r in below if row_class(r) == cases.STABLE]
        bounds = spec.bounds(y)
        per_row.append({"y": y, "bounds": bounds, "tightest": min(bounds, key=bounds.get),
                        "first_fail": first[spec.x.arg] if first else None,
                        "fail_class": row_class(first) if first else None,
                        "last_stable": max(ok) if ok else None})
    return per_row


def _span(values: list[float], unit: str = "x") -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.2g}{unit}" if math.isclose(lo, hi, rel_tol=0.02) else f"{lo:.2g}-{hi:.2g}{unit}"


def caption(spec: MapSpec, rows: list[dict]) -> str:
    """The map in a few sentences: its classes, where each row first fails against each derived
    bound (with the last stable run below, so the boundary lies between), and the guard's record."""
    per_row = boundary(spec, rows)
    counts = Counter(row_class(r) for r in rows)
    parts = [", ".join(f"{n} {c}" for c, n in counts.most_common()) + f" of {len(rows)} runs."]
    failed = [p for p in per_row if p["first_fail"] is not None]
    for name in spec.bounds(spec.y.values[0]):
        # against each bound, the rows where it is the tightest; a bound never tightest, all rows
        mine = [p for p in per_row if p["tightest"] == name]
        where = f"the {len(mine)} rows where it is the tightest bound" if mine else "every row (never the tightest)"
        mine = mine or per_row
        fails = [p for p in mine if p["first_fail"] is not None]
        if fails:
            first = _span([p["first_fail"] / p["bounds"][name] for p in fails])
            text = f"Against {name}, in {where}: first {spec.failure} at {first}"
            stable = [p["last_stable"] / p["bounds"][name] for p in fails if p["last_stable"] is not None]
            if stable:
                text += f", last stable below it at {_span(stable)}"
            if len(fails) < len(mine):
                text += f"; {len(mine) - len(fails)} rows never fail"
        else:
            top = max(r[spec.x.arg] for r in rows if r[spec.y.arg] in {p["y"] for p in mine})
            text = f"Against {name}, in {where}: stable up to {top / max(p['bounds'][name] for p in mine):.2g}x"
        parts.append(text + ".")
    if failed and spec.x_top is not None:
        label, factor = spec.x_top
        parts.append(f"First {spec.failure} at {label} = {_span([p['first_fail'] * factor for p in failed], '')}.")
    if failed:
        kinds = Counter(p["fail_class"] for p in failed)
        parts.append("Rows fail by " + ", ".join(f"{c} ({n})" for c, n in kinds.most_common()) + ".")
        never = [c for c in spec.never if not counts.get(c)]
        if never:
            parts.append("No run " + " or ".join(never) + ".")
    blown = [r for r in rows if row_class(r) == cases.BLOWN_UP and "guard_step" in r]
    if blown:
        missed = sum(1 for r in blown if r["guard_step"] < 0)
        parts.append(f"The viewer's guard flags {len(blown) - missed} of {len(blown)} blow-ups"
                     + (f" and misses {missed} (x: energy past {ENERGY_FACTOR:g}x the physical bound at speeds "
                        "under the guard's limit)." if missed else "."))
    return " ".join(parts)


def write_csv(path: Path, rows: list[dict]) -> None:
    """One row per run; columns: map, class, then every other key in first-seen order."""
    columns = list(FIRST_COLUMNS)
    for row in rows:
        columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, restval="")
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "class": row_class(row)})


def read_csv(path: Path) -> list[dict]:
    """write_csv's rows back: numbers as numbers (each written exactly, so they compare equal to
    the maps' axis values), empty cells left out."""
    def value(text: str):
        for kind in (int, float):
            try:
                return kind(text)
            except ValueError:
                pass
        return text

    with open(path, newline="") as f:  # a row longer than the header: its extra cells are left out
        return [{k: value(v) for k, v in row.items() if isinstance(k, str) and isinstance(v, str) and v != ""}
                for row in csv.DictReader(f)]


def _edges(values: tuple[float, ...], log: bool) -> np.ndarray:
    v = np.log(values) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        mids = np.array([v[0] - 0.5, v[0] + 0.5])
    else:
        inner = 0.5 * (v[1:] + v[:-1])
        mids = np.concatenate([[2 * v[0] - inner[0]], inner, [2 * v[-1] - inner[-1]]])
    return np.exp(mids) if log else mids


def plot(spec: MapSpec, rows: list[dict], text: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    names = list(COLOURS)
    grid = np.full((len(spec.y.values), len(spec.x.values)), np.nan)
    xi = {v: i for i, v in enumerate(spec.x.values)}
    yi = {v: i for i, v in enumerate(spec.y.values)}
    missed = []
    for r in rows:
        c = row_class(r)
        grid[yi[r[spec.y.arg]], xi[r[spec.x.arg]]] = names.index(c)
        if c == cases.BLOWN_UP and r.get("guard_step", 0) < 0:
            missed.append((r[spec.x.arg], r[spec.y.arg]))
    lines = textwrap.wrap(text, 150)
    fig, ax = plt.subplots(figsize=(10, 5.6 + 0.14 * len(lines)))
    fig.subplots_adjust(left=0.08, right=0.68, top=0.82 if spec.x_top else 0.93, bottom=0.1 + 0.028 * len(lines))
    xe, ye = _edges(spec.x.values, spec.x.log), _edges(spec.y.values, spec.y.log)
    ax.pcolormesh(xe, ye, np.ma.masked_invalid(grid), cmap=ListedColormap([COLOURS[n] for n in names]),
                  vmin=-0.5, vmax=len(names) - 0.5, edgecolors="white", linewidth=0.5)
    if spec.x.log:
        ax.set_xscale("log")
    if spec.y.log:
        ax.set_yscale("log")
    handles = [Patch(color=COLOURS[n], label=n) for n in names if n in {row_class(r) for r in rows}]
    if spec.annotate is not None:
        for r in rows:
            if isinstance(r.get(spec.annotate), (int, float)):
                ax.annotate(f"{r[spec.annotate]:.2g}", (r[spec.x.arg], r[spec.y.arg]), ha="center", va="center", fontsize=7)
    if missed:
        ax.plot(*zip(*missed), "kx", ms=6)
        handles.append(Line2D([], [], color="k", marker="x", ls="", label="blown up, guard missed it"))
    fine = (np.geomspace if spec.y.log else np.linspace)(spec.y.values[0], spec.y.values[-1], 400)
    for fn, colour in ((spec.bounds, "k"), (spec.guides, "#555555")):
        if fn is None:
            continue
        curves = {}
        for y in fine:
            for name, x in fn(float(y)).items():
                curves.setdefault(name, []).append(x)
        for k, (name, xs) in enumerate(curves.items()):
            ls = LINE_STYLES[k % len(LINE_STYLES)] if colour == "k" else LINE_STYLES[(k + 2) % len(LINE_STYLES)]
            ax.plot(xs, fine, color=colour, ls=ls, lw=1.6 if colour == "k" else 1.2)
            handles.append(Line2D([], [], color=colour, ls=ls, label=name))
    for name, (x, y) in spec.marks.items():
        ax.plot([x], [y], marker="*", ms=13, color="white", mec="k", ls="")
        ax.annotate(name, (x, y), xytext=(6, 6), textcoords="offset points", fontsize=7.5,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8))
    if spec.marks:
        handles.append(Line2D([], [], marker="*", ms=11, color="white", mec="k", ls="", label="a shipped scene's setting"))
    if spec.hlines is not None:
        for k, (name, y) in enumerate(spec.hlines(rows).items()):
            ax.axhline(y, color="#1f3f9f", ls=LINE_STYLES[k % len(LINE_STYLES)], lw=1.4)
            handles.append(Line2D([], [], color="#1f3f9f", ls=LINE_STYLES[k % len(LINE_STYLES)], label=name))
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xlabel(spec.x.label)
    ax.set_ylabel(spec.y.label)
    ax.set_title(spec.title, fontsize=10, pad=22 if spec.x_top else 6)
    if spec.x_top is not None:
        label, factor = spec.x_top
        top = ax.secondary_xaxis("top", functions=(lambda v: v * factor, lambda s: s / factor))
        top.set_xlabel(label, fontsize=8)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    fig.text(0.02, 0.012, "\n".join(lines), fontsize=8, va="bottom")
    fig.savefig(path, dpi=110, bbox_inches="tight", pad_inches=0.15)  # the axis label and the legend whole
    plt.close(fig)
