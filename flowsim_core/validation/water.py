"""Water measures: a scene's flow (cost, the dam-break front, the count in a closed box, the
self-convergence observable) and the hydrostatic column.

Self-convergence observable (`flow_fields`): the flow binned on a coarse grid at a fixed time, as
three images over the domain (projected onto `plane` in 3D): the water's volume fraction phi (each
particle is a volume h^D, spread over a bin by the density module's B-spline kernel of 2 bins'
support), and the momentum densities phi u / U, phi v / U, with U the scene's characteristic speed.
Volume, not count, so that runs at different spacings compare; read between the two clocks either
side of the time, so that runs at different dt compare. Its error against a fine run is the
relative L2 norm of the difference of the three images together (fit.relative_l2).

Hydrostatic column (`hydrostatic_column`): the scene's first block of water alone in a closed box
as wide as the block and as tall as the tank, under the scene's gravity, settled as the scene
settles (damped, then stopped) for `settle` seconds, then left to itself for `duration` seconds:
- height H: the mean height of the top layer (as many particles as the lattice has in a layer) plus
  h / 2, time-averaged; compared with the lattice's rest height n h (n layers), and with the exact
  rest state of rule (a) on the lattice (`lattice_column_height`);
- the pressure line: the fill S = sum_j w_j / W_C (rule (c)'s, for every method) in slabs 2 h thick,
  farther than R from the floor and from the surface; in a fluid at rest the pressure grows
  linearly with depth, and so does the density of a fluid with a linear equation of state: the
  measure is the rms distance of the slabs' S from their best line, relative to the mean S, with
  the line's relative rise over the depth beside it;
- spurious speeds: rms |v| over the run, relative to sqrt(g H_rest);
- the count, which a closed box keeps exactly.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq, root
from scipy.spatial import cKDTree

from ..density import splat
from ..guard import characteristic_speed
from ..scenes import load_scene, water_of
from ..simulation import Simulation
from .dam_break import FrontRecorder, front_summary
from .runs import TimedRun, settled

KERNEL_BINS = 2.0  # support radius of the binning kernel, in bins
LATTICE_FORMS = ("paper", "contact")  # rule (a)'s forms whose push between two particles depends on them alone


def is_closed(scene) -> bool:
    """No open face, emitter or sink: the count must stay what it was."""
    water = scene.water
    return not scene.domain.open and not water.emitters and not water.sinks


def flow_fields(sim: Simulation, bin_size: float, plane=(0, 1)) -> np.ndarray:
    """(3, ny, nx): volume fraction and momentum densities / U on bins of `bin_size` (module docstring)."""
    scene, water = sim.scene, sim.water
    a, b = plane
    lo, hi = np.array(scene.domain.lower), np.array(scene.domain.upper)
    shape = (max(int(round((hi[b] - lo[b]) / bin_size)), 1), max(int(round((hi[a] - lo[a]) / bin_size)), 1))
    depth = float(np.prod([hi[k] - lo[k] for k in range(scene.dimension) if k not in plane]))
    volume = water_of(scene).spacing ** scene.dimension / depth  # m^2 of the projected plane per particle
    x = np.ascontiguousarray(water.positions[:, [a, b]])
    u = characteristic_speed(scene)
    amounts = np.full(water.count, volume)
    weights = (1.0, water.velocities[:, a] / u, water.velocities[:, b] / u)
    images = [splat(x, amounts * w, lo[[a, b]], hi[[a, b]], shape, KERNEL_BINS) for w in weights]
    return np.stack(images)


def water_flow(scene_name: str, overrides=(), seed: int = 0, duration: float | None = None, observe: float | None = None,
               bin_size: float | None = None, plane=(0, 1), front: bool = False) -> dict:
    """Run a water scene for `duration` s (a dam break with `front`: to T = T_MAX + 0.2) and measure
    it: cost, count, the front's errors against Martin & Moyce, and the flow's fields at `observe`
    s (`field`: flat list, `field_shape`)."""
    sim = settled(load_scene(scene_name, list(overrides)), seed)
    run = TimedRun(sim)
    count_start = sim.water.count
    recorder = FrontRecorder(sim) if front else None
    if recorder is not None:
        duration = recorder.t_end
    elif duration is None:
        duration = observe if observe is not None else sim.scene.steps * sim.dt
    if observe is not None and bin_size is None:
        raise ValueError("water_flow: observing the flow needs its bin_size")
    bins = float(bin_size or 0.0)
    field = None
    while sim.time < duration - 1e-3 * sim.dt or (observe is not None and field is None):
        if observe is not None and field is None:
            field = run.step_reading(observe, lambda: flow_fields(sim, bins, plane))
        else:
            run.step()
        if recorder is not None:
            recorder.record(sim)
    out = {**run.cost(), "count_start": count_start, "count_end": sim.water.count, "closed": is_closed(sim.scene),
           "spacing": water_of(sim.scene).spacing, "dt": sim.dt, "t_end": sim.time}
    if recorder is not None:
        out.update(front_summary(recorder.errors()))
    if field is not None:
        out["field"] = field.ravel().tolist()
        out["field_shape"] = list(field.shape)
    return out


# --------------------------------------------------------------------------------------------------
# The hydrostatic column


def _vector(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def column_overrides(scene) -> list[str]:
    """The scene's first block alone in a closed box as wide as it and as tall as the tank."""
    block = scene.water.blocks[0]
    up = int(np.argmax(np.abs(scene.water.gravity)))
    lower, upper = list(block.lower), list(block.upper)
    lower[up], upper[up] = scene.domain.lower[up], scene.domain.upper[up]
    return [f"domain.lower={_vector(lower)}", f"domain.upper={_vector(upper)}", "domain.open=[]",
            f"water.settle_upper={_vector(upper)}", "water.emitter=[]", "water.sink=[]"]


def lattice_layers(block, spacing: float, axis: int) -> int:
    """Layers of the rest lattice in a block along `axis` (as water.lattice_points fills it)."""
    return int(math.floor((block.upper[axis] - block.lower[axis]) / spacing + 1e-9))


def fill_fractions(positions: np.ndarray, params) -> np.ndarray:
    """S = sum_j w(r_j) / W_C over the neighbours within R (rule (c)'s fill), for any method."""
    tree = cKDTree(positions)
    pairs = tree.query_pairs(params.radius * (1 - 1e-12), output_type="ndarray")
    r = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    w = np.exp(-params.gamma * r / params.radius)
    s = np.bincount(pairs[:, 0], w, len(positions)) + np.bincount(pairs[:, 1], w, len(positions))
    return s / params.lattice_weight


def pressure_line(positions: np.ndarray, params, up: int, height: float) -> dict:
    """The fill S against depth in slabs 2 h thick, R away from floor and surface (`line_fit` of
    the slabs' mean S); NaN for a column too short for three slabs."""
    y = positions[:, up]
    edges = np.arange(params.radius, height - params.radius + 1e-12, 2 * params.spacing)
    if len(edges) < 4:
        return {"line_deviation": math.nan, "line_rise": math.nan}
    s = fill_fractions(positions, params)
    slab = np.digitize(height - y, edges) - 1
    inside = (slab >= 0) & (slab < len(edges) - 1)
    counts = np.bincount(slab[inside], minlength=len(edges) - 1)
    sums = np.bincount(slab[inside], s[inside], minlength=len(edges) - 1)
    full = counts > 0
    deviation, rise = line_fit(0.5 * (edges[1:] + edges[:-1])[full], sums[full] / counts[full])
    return {"line_deviation": deviation, "line_rise": rise}


def line_fit(depth: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """(rms distance of the values from their best line in depth, the line's rise over the depth
    range), both relative to the mean value."""
    slope, intercept = np.polyfit(depth, values, 1)
    residual = values - (slope * depth + intercept)
    mean = float(np.mean(values))
    return float(np.sqrt(np.mean(residual**2)) / mean), float(slope * (depth.max() - depth.min()) / mean)


def hydrostatic_column(scene_name: str, overrides=(), seed: int = 0, settle: float = 1.0, duration: float = 0.1) -> dict:
    """The column at rest (module docstring): height, compression, pressure line, spurious speeds, count."""
    base = load_scene(scene_name, list(overrides))
    scene = base.with_overrides([*column_overrides(base), f"water.settle_time={settle!r}"])
    water = water_of(scene)
    up = int(np.argmax(np.abs(water.gravity)))
    g = float(np.linalg.norm(water.gravity))
    block = water.blocks[0]
    layers = lattice_layers(block, water.spacing, up)
    rest = layers * water.spacing
    sim = settled(scene, seed)
    run = TimedRun(sim)
    count_start = sim.water.count
    per_layer = max(count_start // layers, 1)
    floor = scene.domain.lower[up]
    heights: list[float] = []
    speeds2: list[float] = []
    while sim.time < duration - 1e-3 * sim.dt:
        run.step()
        y = sim.water.positions[:, up]
        top = np.partition(y, len(y) - per_layer)[-per_layer:]
        heights.append(float(top.mean()) + 0.5 * water.spacing - floor)
        speeds2.append(float(np.mean(np.sum(sim.water.velocities**2, axis=1))))
    height = float(np.mean(heights))
    out = {**run.cost(), "count_start": count_start, "count_end": sim.water.count, "layers": layers,
           "height": height, "rest_height": rest, "compression": 1.0 - height / rest,
           "height_error": abs(height / rest - 1.0),
           "spurious_speed": math.sqrt(float(np.mean(speeds2))) / math.sqrt(g * rest),
           "spacing": water.spacing, "dt": sim.dt}
    if getattr(water, "method", "paper") == "paper" and getattr(water, "pressure", "contact") in LATTICE_FORMS:
        out["lattice_height"] = lattice_column_height(water, layers)
    out.update(pressure_line(sim.water.positions, water, up, height))
    return out


def lattice_column_height(params, layers: int, lateral: bool = True) -> float:
    """The exact rest height of a column of `layers` lattice layers under rule (a) and gravity.

    Each layer is a row (2D) or sheet (3D) of the square lattice of spacing h, laterally unchanged
    (as between the box's walls; `lateral=False`: a single file of particles, in a box one spacing
    wide, where the particles have no lateral neighbours); layer k at height y_k feels from every particle of layer j within
    rule (a)'s reach rho, at lateral offset l, the push alpha (1/d^2 - shift) along the line
    between them (d = sqrt(l^2 + (y_k - y_j)^2), d softened to r_min), whose vertical part balances
    g. The bottom layer rests on the floor at the collision skin. Solved for y_2..y_n from the rest
    lattice; returns y_n + h/2 (the top layer's height plus half a spacing, as the column's height
    is measured). Independent of the simulation's code: the rule's formula alone. For the paper's
    and the contact form (LATTICE_FORMS); the density form weights each push by the fills around
    both particles, which this does not model.
    """
    form = getattr(params, "pressure", "contact" if params.pressure_radius is not None else "paper")
    if form not in LATTICE_FORMS:
        raise ValueError(f"lattice_column_height: rule (a)'s {form!r} form is not a pair force of the distance alone")
    h = params.spacing
    g = float(np.linalg.norm(params.gravity))
    reach, shift, r_min = params.pressure_reach, params.pressure_shift, params.softening * h
    m = int(math.floor(reach / h))
    lateral_axes = params.dimension - 1
    grid = np.stack(np.meshgrid(*([np.arange(-m, m + 1)] * lateral_axes), indexing="ij"), -1).reshape(-1, lateral_axes)
    offsets = np.linalg.norm(grid, axis=1) * h
    offsets = offsets[offsets < reach] if lateral else np.zeros(1)  # the lateral offsets a layer reaches, with multiplicity

    def push(dy):
        """The vertical push per unit alpha between two layers dy apart (dy may be an array)."""
        dy = np.asarray(dy, dtype=np.float64)
        total = np.zeros(dy.shape)
        for ell in offsets:
            d = np.sqrt(ell * ell + dy * dy)
            with np.errstate(divide="ignore", invalid="ignore"):
                total += np.where((d < reach) & (dy != 0), (1.0 / np.maximum(d, r_min) ** 2 - shift) * dy / d, 0.0)
        return total

    def net(y_free):
        y = np.concatenate([[params.skin * h], y_free])
        return (params.alpha * np.sum(push(y[:, None] - y[None, :]), axis=1) - g)[1:]

    # start: each gap carrying the weight above it alone (exact when only adjacent layers touch),
    # then the full system, where compressed layers also reach the next but one
    gaps = [brentq(lambda r, w=w: params.alpha * push(r) - w, 1e-3 * h, reach) for w in g * np.arange(layers - 1, 0, -1)]
    solution = root(net, params.skin * h + np.cumsum(gaps), method="hybr")
    if not solution.success:
        return math.nan
    return float(solution.x[-1] + 0.5 * h)
