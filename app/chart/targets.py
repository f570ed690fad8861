"""Each scene's accuracy target, and the cheapest point of the chart that meets it (a
scene defaults to that point). `targets.csv` lists, per scene, its target, its shipped default's
error and cost, and the cheapest charted point of the default's own water method (the paper's
model stays water's default) that meets the target inside the safe region (the measured safe share
of every stability bound, flowsim_core.stability.safe_bounds: a default the viewer would warn
about is no default).

The tolerances, with their reasons:
  dam-break front     10 %: the issue's target for the paper's model against Martin & Moyce.
  self-convergence    10 %: the flow's binned velocity field against its fine run (dt / 8, h / 2),
                      held to the dam break's tolerance against experiment.
  smoke image         twice the scene's noise floor: the image may differ from a fine-dt run by no
                      more than twice what another random seed alone changes (the eye cannot tell
                      the rest from chance).
  flame height        20 %: a chosen tolerance, not a derived one (the flame is the least converged
                      model: its height moves by 17 % from dt to dt / 8 at the default).

A point replaces the default only when it is clearly cheaper (COST_NOISE) and clearly meets the
target: with room for the scene's noise floor (its fine run's twin of another seed), error + floor
<= tolerance. Closer than that, its error is as much chance as accuracy (channel-circle's h = 0.04
read 9.98 % against a floor of 1.9 %). The default itself meets a target at error <= tolerance.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass

from flowsim_core import load_scene, safe_bounds

from .table import finite


@dataclass(frozen=True)
class Target:
    measure: str  # a chart measure (table.MEASURES' names)
    tolerance: float  # the error it may reach; with `of_noise`, a multiple of the noise floor
    of_noise: bool = False


DAM_BREAK = Target("dam-break front", 0.10)
FLOW = Target("self-convergence", 0.10)
SMOKE = Target("smoke image", 2.0, of_noise=True)
TARGETS = {
    "dam-break-2d": DAM_BREAK, "dam-break-3d": DAM_BREAK,
    "channel-circle": FLOW, "channel-u": FLOW, "narrows": FLOW, "inflow-both-sides": FLOW, "stream-3d": FLOW,
    "chimney": SMOKE, "cigarette": SMOKE, "smoke-obstacle": SMOKE,
    "flame": Target("flame height", 0.20),
}
COST_NOISE = 0.8  # a point is cheaper than the default only below 0.8 x its cost: costs (CPU seconds on
# a shared host) of the same work moved by up to 20 % between points of one chart
CANDIDATES = {"default", "draft", "dt", "spacing", "radius", "count"}  # not the fine runs nor their twins


def inside_safe_region(row: dict) -> bool:
    scene = load_scene(row["scene"], row["overrides"].split())
    return safe_bounds(scene).margin >= 1.0


def noise_floor(target: Target, rows: list[dict], scene: str) -> float:
    """The scene's smallest twin error on the target's measure (0 where it has no twin)."""
    floors = [r["error"] for r in rows if r["scene"] == scene and r["measure"] == target.measure
              and r["study"] == "noise" and finite(r["error"])]
    return min(floors) if floors else (math.nan if target.of_noise else 0.0)


def tolerance(target: Target, rows: list[dict], scene: str) -> float:
    floor = noise_floor(target, rows, scene)
    return target.tolerance * floor if target.of_noise else target.tolerance


def clear_tolerance(target: Target, rows: list[dict], scene: str) -> float:
    """The error a point may reach to replace the default (module docstring)."""
    tol = tolerance(target, rows, scene)
    return tol if target.of_noise else tol - noise_floor(target, rows, scene)


def defaults_against_targets(rows: list[dict]) -> list[dict]:
    """One row per charted scene with a target: the default's error and cost, and the cheapest
    point that meets the target inside the safe region."""
    out = []
    for scene in sorted({r["scene"] for r in rows} & set(TARGETS)):
        target = TARGETS[scene]
        tol = tolerance(target, rows, scene)
        mine = [r for r in rows if r["scene"] == scene and r["measure"] == target.measure and not r["status"]
                and r["study"] in CANDIDATES and finite(r["error"]) and finite(r["cost"])]
        default = next((r for r in mine if r["default"]), None)
        if default is not None:  # the paper's model stays water's default method
            mine = [r for r in mine if r["method"] == default["method"]]
        clear = clear_tolerance(target, rows, scene)
        meeting = [r for r in mine if (r["error"] <= tol if r is default else r["error"] <= clear)
                   and inside_safe_region(r)]
        best = min(meeting, key=lambda r: r["cost"], default=None)
        if default in meeting and best["cost"] > COST_NOISE * default["cost"]:
            best = default  # cheaper only within the costs' noise
        out.append({
            "scene": scene, "measure": target.measure, "tolerance": tol,
            "default_error": default["error"] if default else math.nan,
            "default_cost": default["cost"] if default else math.nan,
            "cheapest_meeting": _label(best), "cheapest_error": best["error"] if best else math.nan,
            "cheapest_cost": best["cost"] if best else math.nan,
            "default_is_cheapest": best is not None and best is default,
        })
    return out


def _label(row: dict | None) -> str:
    if row is None:
        return "none"
    return f"{row['study']} {row['method'] or row['integrator']} dt={row['dt']:.3g}"


def write_targets(rows: list[dict], path, extra: dict[str, dict] | None = None) -> list[dict]:
    """targets.csv at `path`; returns its rows (defaults_against_targets), each with the columns
    `extra` gives its scene (the auto level's start, ladder.start_columns)."""
    table = defaults_against_targets(rows)
    for row in table:
        row.update((extra or {}).get(row["scene"], {}))
    with open(path, "w", newline="") as f:
        columns = list(dict.fromkeys(k for row in table for k in row)) or ["scene"]
        writer = csv.DictWriter(f, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(table)
    return table
