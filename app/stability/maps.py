"""The stability maps: what each sweeps, and the derived bounds drawn over it (MODEL.md §4).

A map is a grid of runs of one case of flowsim_core.stability_cases over two axes, x and y; every
other argument is fixed. `bounds(y)` gives the derived bounds at row y as x positions (a largest
safe dt, or for the obstacle map a speed), by name: the plot draws each as a curve and the caption
measures the observed boundary against the tightest one. `guides(y)` are drawn too (in grey) but
not measured against: an estimate the bound replaces, a length to compare a step with. `marks`
are shipped scenes' settings, drawn as stars.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flowsim_core import (
    CFL,
    FORMS,
    INTEGRATORS,
    TURN_DRIFT,
    cfl_dt_bound,
    load_scene,
    pressure_form,
    pressure_omega_estimate,
    rotation_dt_bound,
    safe_bounds,
    scene_bounds,
    scene_names,
)
from flowsim_core import stability_cases as cases

CASES = "flowsim_core.stability_cases"


@dataclass(frozen=True)
class Axis:
    arg: str  # the case's keyword argument
    label: str
    values: tuple[float, ...]
    log: bool = True


@dataclass(frozen=True)
class MapSpec:
    name: str
    title: str
    measure: str  # module:function of the case
    x: Axis
    y: Axis
    bounds: Callable[[float], dict[str, float]]  # row y -> {bound name: x position}
    fixed: dict = field(default_factory=dict)
    failure: str = "failure"  # what the caption calls the first non-stable run of a row
    guides: Callable[[float], dict[str, float]] | None = None  # row y -> {name: x}, drawn only
    hlines: Callable[[list[dict]], dict[str, float]] | None = None  # rows -> {name: y} lines
    marks: dict[str, tuple[float, float]] = field(default_factory=dict)  # scene -> (x, y)
    x_top: tuple[str, float] | None = None  # a second x scale on top: (label, factor)
    never: tuple[str, ...] = ()  # classes the caption says no run had, when none did
    annotate: str | None = None  # a measure written in each cell


def geometric(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.geomspace(lo, hi, n))


def water_bounds(y_arg: str, **fixed) -> Callable[[float], dict[str, float]]:
    """Row y -> the box's bounds (stability.scene_bounds: rule (a) for the paper's method, and CFL
    at the scene's characteristic speed, the free fall's) with the case's argument y_arg = y."""

    def bounds(y: float) -> dict[str, float]:
        return scene_bounds(cases.box_scene(1e-4, **{**fixed, y_arg: y})).limits

    return bounds


def water_guides(y_arg: str, **fixed) -> Callable[[float], dict[str, float]]:
    """Row y -> the measured safe region (stability.safe_bounds) and, for the forms it is written
    for (paper, contact), MODEL.md's estimate of rule (a)'s bound, 2 / sqrt(n 2 alpha / h^3)."""

    def guide(y: float) -> dict[str, float]:
        scene = cases.box_scene(1e-4, **{**fixed, y_arg: y})
        out = {"safe region (stability.safe_bounds)": safe_bounds(scene).dt_bound}
        w = scene.water
        if pressure_form(w) != "density":
            out["rule (a), MODEL.md's estimate"] = 2.0 / pressure_omega_estimate(w.alpha, w.spacing, w.pressure_reach,
                                                                                  w.dimension)
        return out

    return guide


def _beta_lines(rows: list[dict]) -> dict[str, float]:
    """beta S = 1 at rest (S = 1) and at the most compressed fill S that the stable runs reached."""
    fills = [r["fill_max"] for r in rows if r.get("class") == cases.STABLE and r.get("fill_max")]
    lines = {"beta S = 1 at rest": 1.0}
    if fills:
        lines[f"beta S = 1 at S = {np.median(fills):.2f} (median largest S)"] = 1.0 / float(np.median(fills))
    return lines


FORM_TITLES = {"paper": "paper's form (all of C)", "contact": "contact form (reach 1.28 h)",
               "density": "density form (S > 1 pushes)"}


def water_maps(quick: bool) -> list[MapSpec]:
    """(dt, alpha) for each of rule (a)'s forms, (dt, beta) for the dam break's own form, (dt, R) for
    the paper's form and the dam break's (in the contact form R does not reach rule (a))."""
    n_y = 6 if quick else 11
    dam = load_scene(cases.BOX_SCENE).water
    own = pressure_form(dam)

    def water_map(name: str, what: str, y: Axis, form: str, mark_y: float, **kw) -> MapSpec:
        return MapSpec(
            name, f"Water in a box, rule (a)'s {FORM_TITLES[form]}{what}: dt against {name.split('-')[1]}",
            f"{CASES}:water_box", Axis("dt", "dt (s)", water_dts(quick)), y, water_bounds(y.arg, pressure=form),
            fixed={"pressure": form}, failure="blow-up", guides=water_guides(y.arg, pressure=form),
            marks={cases.BOX_SCENE: (dam.dt, mark_y)} if form == own else {}, **kw)

    maps = []
    for form in (f for f in FORMS if cases.available(pressure=f)):
        alpha0 = cases.form_preset(form, dam.spacing, float(np.linalg.norm(dam.gravity)))["alpha"]
        unit = "30 g h^2" if form != "density" else f"{alpha0:g} m^3/s^2"
        maps.append(water_map(f"water-alpha-{form}", "", Axis("alpha_scale", f"alpha / ({unit})", geometric(0.1, 100.0, n_y)),
                              form, dam.alpha / alpha0))
    betas = tuple(np.linspace(0.0, 1.0, n_y).round(3))
    maps.append(water_map("water-beta", " (the dam break's)",
                          Axis("beta", "beta (rule (c), per reference clock)", betas, log=False), own, dam.beta,
                          hlines=_beta_lines))
    radii = tuple(np.linspace(1.5, 4.0, n_y).round(3))
    for form in dict.fromkeys(("paper", own)):
        if form != "contact":
            maps.append(water_map(f"water-radius-{form}", "", Axis("radius", "R / h (rule (a)'s reach)", radii, log=False),
                                  form, dam.radius / dam.spacing))
    return maps


def water_dts(quick: bool) -> tuple[float, ...]:
    """The water maps' dt axis, up to 13 ms (13x CFL's bound), from 0.1 ms in the quick maps and
    50 us (3000 steps a run) in the full ones."""
    return geometric(1e-4, 1.3e-2, 9) if quick else geometric(5e-5, 1.3e-2, 25)


def pbf_maps(quick: bool) -> list[MapSpec]:
    iterations = (1, 2, 4, 8) if quick else (1, 2, 3, 4, 6, 8, 12, 16)
    return [
        MapSpec("pbf", "PBF water in a box under gravity: dt against iterations (numbers: the largest fill S)",
                f"{CASES}:water_box", Axis("dt", "dt (s)", water_dts(quick)),
                Axis("iterations", "iterations K", tuple(float(k) for k in iterations)),
                water_bounds("iterations", method="pbf"), fixed={"method": "pbf"}, annotate="fill_max"),
    ]


def eddy_scenes() -> dict[str, tuple[float, float, str]]:
    """Shipped smoke and fire scenes of the plane: name -> (dt, fastest eddy's omega, integrator)
    (a 3D scene's eddies are vortex rings: ring_maps)."""
    out = {}
    for name in scene_names():
        scene = load_scene(name)
        if scene.dimension != 2:
            continue
        for model in ("fire", "smoke"):  # the flame's fire eddies turn fastest
            params = scene.models_params.get(model)
            if params is not None:
                omega = max([params.eddies.omega_max] + [abs(e.omega) for e in params.eddies.fixed])
                out[f"{name} ({model})"] = (scene.dt, omega, getattr(params, "integrator", "midpoint"))
    return out


def smoke_maps(quick: bool) -> list[MapSpec]:
    n_dt, n_y = (12, 6) if quick else (25, 11)
    scenes = eddy_scenes()
    out = []
    for integrator in INTEGRATORS:
        def bounds(omega: float, integrator=integrator) -> dict[str, float]:
            return {f"drift {TURN_DRIFT:.0%} per turn": rotation_dt_bound(omega, integrator=integrator)}

        def guides(omega: float) -> dict[str, float]:
            # the tracer's eddy: core a = 0.2 m (smoke.core_orbit_drift), rim speed omega a
            return {f"CFL on the core ({CFL} a / omega a)": cfl_dt_bound(0.2, omega * 0.2)}

        out.append(MapSpec(
            f"smoke-{integrator}", f"Smoke tracer round an eddy's core, {integrator} integrator: dt against omega",
            f"{CASES}:smoke_orbit", Axis("dt", "dt (s)", geometric(2e-3, 0.5, n_dt)),
            Axis("omega", "omega (rad/s)", geometric(0.5, 16.0, n_y)), bounds,
            fixed={"integrator": integrator}, failure="drift past the tolerance", guides=guides,
            marks=_by_point({name: (dt, omega) for name, (dt, omega, used) in scenes.items() if used == integrator})))
    return out


def _by_point(marks: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """One label per point: scenes at the same setting share it ("chimney (smoke), smoke-obstacle (smoke)")."""
    names: dict[tuple[float, float], list[str]] = {}
    for name, point in marks.items():
        names.setdefault(point, []).append(name)
    return {", ".join(group): point for point, group in names.items()}


def obstacle_maps(quick: bool) -> list[MapSpec]:
    base = load_scene(cases.BOX_SCENE).water
    h, dt = base.spacing, base.dt
    n_v, n_y = (9, 5) if quick else (17, 9)

    def bounds(thickness: float) -> dict[str, float]:
        return {f"CFL (v dt = {CFL} h)": CFL * h / dt}

    def guides(thickness: float) -> dict[str, float]:
        return {"v dt = thickness": thickness * h / dt, f"v dt = skin ({base.skin} h)": base.skin * h / dt}

    return [MapSpec(
        "obstacle", f"Particles against a thin plate (20 deg off the grid), h = {h * 1e3:g} mm, dt = {dt * 1e3:g} ms",
        f"{CASES}:plate_impact", Axis("speed", "impact speed (m/s)", geometric(0.1 * h / dt, 16 * h / dt, n_v)),
        Axis("thickness", "plate thickness / h", geometric(0.1, 4.0, n_y)), bounds, guides=guides,
        x_top=("step length v dt / h", dt / h), never=(cases.PENETRATED,))]


def ring_scenes() -> dict[str, tuple[float, float, str, float, str]]:
    """Shipped 3D smoke scenes whose free rings are stability_cases' ring (its radius and core):
    name -> (dt, the rings' node spacing / delta, the smoke's integrator, their circulation, their
    nodes' own step)."""
    out = {}
    for name in scene_names():
        scene = load_scene(name)
        smoke = scene.models_params.get("smoke")
        if scene.dimension != 3 or smoke is None:
            continue
        rings = [r for r in smoke.eddies.fixed if r.free and np.isclose(r.radius, cases.RING_RADIUS)
                 and np.isclose(r.core, cases.RING_CORE)]
        if rings:
            spacing = 2.0 * np.sin(np.pi / rings[0].nodes) / rings[0].core
            out[name] = (scene.dt, float(spacing), smoke.integrator, rings[0].circulation, smoke.eddies.integrator)
    return out


def ring_maps(quick: bool) -> list[MapSpec]:
    """3D smoke: a free vortex ring's nodes (dt against their spacing / delta, resampling off) and a
    smoke tracer round a fixed ring's core for each integrator (dt against the circulation)."""
    n_dt, n_y = (7, 6) if quick else (13, 9)
    scenes = ring_scenes()
    delta = cases.RING_RADIUS * cases.RING_CORE
    speed = cases.RING_CIRCULATION / (4 * np.pi * cases.RING_RADIUS) * (np.log(8 / cases.RING_CORE) - 1)

    def ring_bounds(spacing: float) -> dict[str, float]:
        return {"shortest wave (estimate: dt = 4 pi delta s / Gamma)": cases.shortest_wave_dt(spacing)}

    def ring_guides(spacing: float) -> dict[str, float]:
        return {f"the ring travels {CFL} spacings a step": CFL * spacing * delta / speed}

    spacings = (0.25, 0.4, 0.6, 1.0, 2.0, 3.0) if quick else geometric(0.2, 4.0, n_y)
    maps = []
    for step in ("midpoint", "extrapolated"):  # the nodes' own step (eddies.integrator); the default's map first
        maps.append(MapSpec(
            "rings-spacing" if step == "midpoint" else f"rings-spacing-{step}",
            f"A free vortex ring (R = {cases.RING_RADIUS:g} m, R/delta = {1 / cases.RING_CORE:g}), its nodes by the "
            f"{step} step, resampling off:\ndt against node spacing (numbers: largest |r / R - 1|, stable within "
            f"{cases.RING_BAND:.0%})",
            f"{CASES}:ring_stability", Axis("dt", "dt (s)", geometric(1e-3, 0.1, n_dt)),
            Axis("spacing", "node spacing / delta", tuple(float(v) for v in spacings)), ring_bounds,
            fixed={"integrator": step}, failure="deformation past the band", guides=ring_guides, annotate="deviation",
            marks=_by_point({name: (dt, spacing) for name, (dt, spacing, _, _, used) in scenes.items() if used == step})))
    for integrator in INTEGRATORS:
        def bounds(circulation: float, integrator=integrator) -> dict[str, float]:
            omega = cases.ring_core_omega(circulation)
            return {f"drift {TURN_DRIFT:.0%} per turn at the core's omega": rotation_dt_bound(omega, integrator=integrator)}

        maps.append(MapSpec(
            f"rings-core-{integrator}", f"Smoke tracer round a fixed vortex ring's core (r = delta / 2), {integrator} "
            "integrator: dt against circulation", f"{CASES}:ring_core_orbit",
            Axis("dt", "dt (s)", geometric(2e-4, 0.05, n_dt + 2)),
            Axis("circulation", "circulation (m^2/s)", geometric(0.01, 0.2, n_y)), bounds,
            fixed={"integrator": integrator}, failure="drift past the tolerance",
            marks=_by_point({name: (dt, gamma) for name, (dt, _, used, gamma, _) in scenes.items() if used == integrator})))
    return maps


def all_maps(quick: bool) -> list[MapSpec]:
    maps = water_maps(quick)
    if cases.available(method="pbf"):  # water.method = "pbf": another change adds it
        maps += pbf_maps(quick)
    return maps + smoke_maps(quick) + ring_maps(quick) + obstacle_maps(quick)
