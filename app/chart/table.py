"""From the points' results to the chart's rows: one row per point and measure, its error against
what the measure names, its cost, the fitted orders of convergence and the Pareto fronts.

Runs compared with a fine run find it by their group: the same scene and measure run and the same
water method or smoke integrator, with study "reference". Its twin of another particle seed
(study "noise") gives the noise floor: an error below it is luck, not accuracy.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass

from flowsim_core import ParamError
from flowsim_core.validation import fit_order, relative_l2


@dataclass(frozen=True)
class Measure:
    """One panel: `error(result, reference)` -> the error, or None where it does not apply."""

    name: str
    model: str
    against: str
    unit: str
    runs: tuple[str, ...]
    error: Callable[[dict, dict | None], float | None]
    compared: bool = False  # against the group's fine run


def _count_error(r, _):
    if not r.get("closed", r.get("fn") == "hydrostatic_column"):
        return None
    return abs(r["count_end"] - r["count_start"]) / r["count_start"]


def _field_error(r, ref):
    return relative_l2(r["field"], ref["field"]) if "field" in r else None


def _flame_colours(r, ref):
    return max(abs(r[k] - ref[k]) for k in ("white", "yellow", "red"))


def _flame_height(r, ref):
    return abs(r["height"] / ref["height"] - 1.0) if ref["height"] > 0 else None


MEASURES = (
    Measure("dam-break front", "water", "Martin & Moyce 1952, every T <= 3", "worst |relative error| of the front",
            ("water_flow",), lambda r, _: r.get("front_worst")),
    Measure("self-convergence", "water", "fine run (dt/8, h/2): binned volume and momentum at a fixed time",
            "relative L2 distance", ("water_flow",), _field_error, compared=True),
    Measure("closed-box count", "water", "the count at the start (exact: 0 lost)", "|N_end - N_start| / N_start",
            ("water_flow", "hydrostatic_column"), _count_error),
    Measure("hydrostatic height", "water", "the lattice's rest height n h", "|H / (n h) - 1|",
            ("hydrostatic_column",), lambda r, _: r.get("height_error")),
    Measure("hydrostatic pressure line", "water", "a line: fill S linear in depth", "rms distance from the line / mean S",
            ("hydrostatic_column",), lambda r, _: r.get("line_deviation")),
    Measure("hydrostatic spurious speed", "water", "rest (0)", "rms |v| / sqrt(g H)",
            ("hydrostatic_column",), lambda r, _: r.get("spurious_speed")),
    Measure("orbit drift", "smoke", "the exact orbit round a Rankine core at the scene's omega_max", "|r - r0| / r0 per turn",
            ("smoke_flow",), lambda r, _: r.get("orbit_drift")),
    Measure("smoke ledger", "smoke", "emitted = present + dissipated + removed + left", "worst |imbalance| / emitted",
            ("smoke_flow", "flame", "smoke_flow_3d"), lambda r, _: r.get("ledger_error")),
    Measure("smoke image", "smoke", "fine-dt run (dt/8): density images at 4 times", "relative L2 distance",
            ("smoke_flow",), _field_error, compared=True),
    Measure("smoke density grid (3D)", "smoke", "fine-dt run (dt/8): 3D density grids at 2 times", "relative L2 distance",
            ("smoke_flow_3d",), _field_error, compared=True),
    Measure("ring speed", "smoke", "the thin-ring speed G/(4 pi R) (ln(8R/delta) - 1), over R/delta, nodes, dt",
            "|U / U_formula - 1|", ("ring_speed",), lambda r, _: r.get("speed_error")),
    Measure("ring field divergence", "smoke", "0 (u = curl of a tapered potential): complex-step derivatives",
            "max |div u| / |grad u|", ("ring_speed",), lambda r, _: r.get("divergence_error")),
    Measure("flame height", "fire", "fine-dt run (dt/8): time-mean 95 % height", "|h / h_ref - 1|",
            ("flame",), _flame_height, compared=True),
    Measure("flame colours", "fire", "fine-dt run (dt/8): time-mean white, yellow, red shares", "largest |share - share_ref|",
            ("flame",), _flame_colours, compared=True),
)

COLUMNS = ["scene", "measure", "method", "integrator", "study", "default", "spacing", "particles", "dt", "dt/bound", "R/h",
           "error", "cost", "order", "pareto", "status"]
TEXT_COLUMNS = {"scene", "measure", "method", "integrator", "study", "status", "overrides"}
RENAMED = {"spacing_m": "spacing", "dt_over_bound": "dt/bound", "R_over_h": "R/h"}
NOT_RAW = {"field", "field_shape", "estimate", "failed", "fn", "scene", "method", "integrator", "study", "default", "plane",
           "dt_bound"}


def group(r: dict) -> tuple:
    return (r["scene"], r["fn"], r.get("method", ""), r.get("integrator", ""))


def status(r: dict) -> str:
    """Why a point has no result ("" when it has one): it blew up, or it raised (sweep.evaluate)."""
    if r.get("failed"):
        return f"blew up: {r['failed']}"
    if isinstance(r.get("error"), str):
        return f"raised: {r['error']}"
    return ""


def build_rows(results: list[dict]) -> tuple[list[dict], dict]:
    """-> (rows, orders): orders[(scene, method)] = {"dt": p, "h": p} from the self-convergence studies."""
    refs = {group(r): r for r in results if r.get("study") == "reference" and not status(r)}
    rows = []
    for r in results:
        ref = refs.get(group(r))
        for m in MEASURES:
            if r["fn"] not in m.runs or (m.compared and (ref is None or r is ref)):
                continue
            if r["study"] == "noise" and not m.compared:
                continue  # the reference's twin says nothing new about what is not compared with it
            failed = status(r)
            if failed:
                if m.name == "closed-box count" or (m.name == "dam-break front" and not r.get("front")):
                    continue
                rows.append(_row(r, m, math.nan, failed))
                continue
            error = m.error(r, ref)
            if error is not None:
                rows.append(_row(r, m, float(error), ""))
    orders = fit_orders(rows, refs)
    mark_pareto(rows)
    return rows, orders


def _row(r: dict, m: Measure, error: float, failed: str) -> dict:
    row = {"scene": r["scene"], "measure": m.name, "method": r.get("method", ""), "integrator": r.get("integrator", ""),
           "study": r["study"], "default": bool(r.get("default")), "error": error, "cost": r.get("cost", math.nan),
           "order": "", "pareto": False, "status": failed}
    for key, value in r.items():
        key = RENAMED.get(key, key)
        if key not in row and key not in NOT_RAW and not isinstance(value, (list, dict)):
            row[key] = value
    return row


def fit_orders(rows: list[dict], refs: dict) -> dict:
    """The order of each self-convergence study (plan.py): in dt at the reference's h, in h at its dt."""
    orders = {}
    for scene, _fn, method, _ in refs:
        for study, key, axis in (("conv-dt", "dt", "dt"), ("conv-h", "spacing", "h")):
            mine = [row for row in rows if row["measure"] == "self-convergence" and row["scene"] == scene
                    and row["method"] == method and row["study"] == study and not row["status"]]
            if not mine:
                continue
            p, _ = fit_order([row[key] for row in mine], [row["error"] for row in mine])
            orders.setdefault((scene, method), {})[axis] = p
            for row in mine:
                row["order"] = p
    return orders


def mark_pareto(rows: list[dict]) -> None:
    """Per measure and scene: the points no other point beats on both cost and error."""
    by = {}
    for row in rows:
        if finite(row["error"]) and finite(row["cost"]) and row["study"] != "noise":
            by.setdefault((row["measure"], row["scene"]), []).append(row)
    for members in by.values():
        for row in members:
            row["pareto"] = not any(o["cost"] <= row["cost"] and o["error"] <= row["error"]
                                    and (o["cost"] < row["cost"] or o["error"] < row["error"]) for o in members)


def noise_floors(rows: list[dict]) -> list[dict]:
    """The rows of the references' twins: each one's error is the floor of what its measure resolves
    for its scene and series."""
    return [row for row in rows if row["study"] == "noise" and finite(row["error"])]


def finite(x) -> bool:
    """x is a finite number (a measure's error or cost; NaN marks none)."""
    return isinstance(x, (int, float)) and math.isfinite(x)


def write_csv(rows: list[dict], path) -> None:
    raw = sorted({k for row in rows for k in row} - set(COLUMNS) - {"overrides"})
    columns = COLUMNS + raw + ["overrides"]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, columns, extrasaction="ignore")
        writer.writeheader()
        for row in sorted(rows, key=lambda r: (r["scene"], r["measure"], r["method"], r["integrator"], r["study"], r["dt"])):
            writer.writerow({k: _cell(row.get(k, "")) for k in columns})


def read_csv(path) -> list[dict]:
    """chart.csv's rows as `build_rows` made them: numbers as floats (NaN for none), True and False
    as booleans, the rest as text. A missing or foreign file is bad input."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ParamError(f"{path}: cannot read the chart ({exc.strerror or exc})") from None
    if rows and not set(COLUMNS) <= set(rows[0]):
        raise ParamError(f"{path}: not a chart.csv (its columns lack {sorted(set(COLUMNS) - set(rows[0]))})")
    return typed(rows)


def typed(rows: list[dict]) -> list[dict]:
    """Rows of chart.csv as read by csv (all text) typed as `build_rows` made them (read_csv)."""
    return [{k: _value(k, v) for k, v in row.items()} for row in rows]


def _value(key: str, text: str):
    if text in ("True", "False"):
        return text == "True"
    if key in TEXT_COLUMNS:
        return text
    try:
        return float(text)
    except ValueError:
        return math.nan if key in ("error", "cost") else text


def orders_of(rows: list[dict]) -> dict:
    """fit_orders' result read back from the rows' `order` column."""
    orders: dict = {}
    for row in rows:
        if row["measure"] == "self-convergence" and finite(row["order"]):
            axis = {"conv-dt": "dt", "conv-h": "h"}.get(row["study"])
            if axis:
                orders.setdefault((row["scene"], row["method"]), {})[axis] = row["order"]
    return orders


def _cell(value):
    return f"{value:.6g}" if isinstance(value, float) else value
