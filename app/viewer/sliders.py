"""The parameter sliders: which of a scene's parameters get one (each model's, as its registry entry
lists them: flowsim_core.models), and how a slider's value maps to the parameter; and the checks of
every number a browser sends (`checked_number`, the seed's and the obstacle scale's ranges), made
on the server whatever the browser's widget allows. No viser here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from flowsim_core import MODELS, STEP_SLIDERS, Slider, lookup_param, nice_step

SliderSpec = Slider  # a model's slider, as its registry entry gives it (flowsim_core.slider_specs)


def _raw_has_parent(scene, key: str) -> bool:
    """set_param walks the scene's tables: every table above the key must be in the file."""
    node = scene.raw
    for part in key.split(".")[:-1]:
        if not isinstance(node, dict) or not isinstance(node.get(part), dict):
            return False
        node = node[part]
    return True


def sliders_for(scene) -> list[SliderSpec]:
    """The sliders of the models this scene uses, and only those: each model's from its registry
    entry (flowsim_core.models), those of the method it runs (`water.method`) first."""
    specs = []
    for entry in MODELS:
        params = entry.params_of(scene)
        if params is not None:
            specs += entry.sliders_for(params)
    if scene.water is None:
        specs += STEP_SLIDERS
    out = []
    for spec in specs:
        v = lookup_param(scene, spec.key)
        if v is None or not _raw_has_parent(scene, spec.key):
            continue
        if spec.part == "direction" and isinstance(v, tuple) and len(v) == 3 and v[2] != 0.0:
            continue  # a direction in the x-y plane only
        out.append(spec)
    owners = {s.key.split(".")[0] for s in out if ".eddies." in s.key}
    if len(owners) > 1:  # a flame's eddies and its smoke's: say whose
        out = [dataclasses.replace(s, label=f"{s.key.split('.')[0]} {s.label}") if ".eddies." in s.key else s
               for s in out]
    return out


def vector_parts(v) -> tuple[float, float]:
    """(magnitude, direction in degrees) of a gravity (from -y) or wind (from +x) vector."""
    arr = np.asarray(v, dtype=float)
    return float(np.linalg.norm(arr)), 0.0 if not np.any(arr[:2]) else float(np.degrees(np.arctan2(arr[1], arr[0])))


def gravity_direction(v) -> float:
    arr = np.asarray(v, dtype=float)
    if not np.any(arr[:2]):
        return 0.0
    return float(np.degrees(np.arctan2(arr[0], -arr[1])))  # 0 = straight down -y, + toward +x


def compose_vector(key: str, magnitude: float, direction_deg: float, old) -> list[float]:
    """The vector from its sliders' (magnitude, direction in degrees); `old` the current value, whose
    length (2 or 3) it keeps."""
    a = math.radians(direction_deg)
    if key.endswith("gravity"):
        xy = (magnitude * math.sin(a), -magnitude * math.cos(a))
    else:
        xy = (magnitude * math.cos(a), magnitude * math.sin(a))
    out = [xy[0], xy[1]]
    if len(old) == 3:
        out.append(0.0)
    return out


ANGLE_PARTS = ("azimuth", "elevation")  # a 3D vector's direction, in degrees (slider_specs.ring_sliders)
VECTOR_PARTS = ("magnitude", "direction", *ANGLE_PARTS)  # the sliders that compose one vector


def vector_angle(part: str, v) -> float | None:
    """A 3D vector's azimuth (degrees from +x toward +z, about the vertical y) or elevation (degrees
    above the horizontal x-z plane); None where it has none: a zero vector has neither, a vertical
    one no azimuth."""
    x, y, z = (float(c) for c in v)
    horizontal = math.hypot(x, z)
    if part == "azimuth":
        return math.degrees(math.atan2(z, x)) if horizontal > 0.0 else None
    return math.degrees(math.atan2(y, horizontal)) if horizontal > 0.0 or y != 0.0 else None


def compose_angles(magnitude: float, azimuth_deg: float, elevation_deg: float) -> list[float]:
    """The 3D vector from its sliders' magnitude, azimuth and elevation (vector_angle's):
    (m cos e cos a, m sin e, m cos e sin a), y up."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return [magnitude * math.cos(e) * math.cos(a), magnitude * math.sin(e), magnitude * math.cos(e) * math.sin(a)]


def range_keys(key: str) -> tuple[str, str, str]:
    """A range slider on `X_min` (slider_specs: part "range"): the pair it shows, `X_min` and
    `X_max`, and the key its value is sent as, `X_range`."""
    stem = key.removesuffix("_min")
    return stem + "_min", stem + "_max", stem + "_range"


def slider_value(spec: SliderSpec, scene):
    v = lookup_param(scene, spec.key)
    if spec.part == "magnitude":
        return float(np.linalg.norm(np.asarray(v, dtype=float)))
    if spec.part == "direction":
        return gravity_direction(v) if spec.key.endswith("gravity") else vector_parts(v)[1]
    if spec.part in ANGLE_PARTS:  # 0 where the vector has no such angle (the panel keeps what it showed)
        angle = vector_angle(spec.part, v)
        return 0.0 if angle is None else angle
    if spec.part == "range":
        return (float(v), float(lookup_param(scene, range_keys(spec.key)[1])))
    if spec.part == "int":
        return int(v)
    if spec.part == "per_spacing":
        return float(v) / spacing_of(spec, scene)
    return float(v)


def spacing_of(spec: SliderSpec, scene) -> float:
    """The spacing of a per_spacing slider's table (`water.radius`: `water.spacing`)."""
    return float(lookup_param(scene, spec.key.rsplit(".", 1)[0] + ".spacing"))


def round_up(x: float) -> float:
    step = nice_step(x) * 10
    return math.ceil(x / step) * step if step > 0 else x


# ------------------------------------------------------------------------------------------------
# values as a browser sends them: anything (NaN, inf, 1e30, a string, a list, None, a bool)

SEED_MAX = 2**32 - 1  # seeds: whole numbers in [0, SEED_MAX] (a browser's numbers are exact to 2**53)
OBSTACLE_SCALE = (0.5, 1.5, 0.01)  # the Scale slider (lo, hi, step): × the obstacle's size when added


def checked_number(value, lo: float, hi: float, integer: bool = False) -> float:
    """`value` if it is a finite number within [lo, hi] (and whole, for `integer`), as a float;
    else ValueError saying why. A bool is not a number here. A value a hair past an end (a
    slider's float steps, a billionth of the range) is taken as that end."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{brief(value)} is not a number")
    try:
        x = float(value)
    except OverflowError:  # an int past float's range
        raise ValueError(f"{brief(value)} is outside [{_num(lo)}, {_num(hi)}]") from None
    if not math.isfinite(x):
        raise ValueError(f"{x} is not a finite number")
    slack = 0.0 if integer else 1e-9 * abs(hi - lo)
    if not lo - slack <= x <= hi + slack:
        raise ValueError(f"{_num(x)} is outside [{_num(lo)}, {_num(hi)}]")
    x = min(max(x, lo), hi)
    if integer and x != math.floor(x):
        raise ValueError(f"{_num(x)} is not a whole number")
    return x


def checked_seed(value) -> int:
    """A seed as a browser sends it: a whole number in [0, SEED_MAX]."""
    try:
        return int(checked_number(value, 0, SEED_MAX, integer=True))
    except ValueError as exc:
        raise ValueError(f"seed: {exc}") from None


def checked_choice(value, choices) -> str:
    """A dropdown's value: one of its options, exactly."""
    if not isinstance(value, str) or value not in list(choices):
        raise ValueError(f"{brief(value)} is not one of the choices")
    return value


def checked_bool(value) -> bool:
    """A checkbox's value: true or false (viser casts what a browser sends with bool())."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{brief(value)} is not true or false")
    return bool(value)


def checked_range(value, lo: float, hi: float) -> tuple[float, float]:
    """A range slider's value: two numbers within [lo, hi], the first not above the second."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{brief(value)} is not a pair of numbers")
    a, b = (checked_number(x, lo, hi) for x in value)
    if a > b:
        raise ValueError(f"({_num(a)}, {_num(b)}) is not ordered")
    return a, b


def checked_pose(position, wxyz, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """A gizmo's pose as a browser sends it: a position (3 finite numbers, within the domain
    grown by its own extent on every side: a coordinate of 1e300 would overflow the obstacle's
    arithmetic) and a rotation (4 finite numbers, not all zero), as (position, unit wxyz)."""
    p = _finite_vector(position, 3, "position")
    q = _finite_vector(wxyz, 4, "rotation")
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    reach = float((hi - lo).max())
    lo3, hi3 = np.full(3, -reach), np.full(3, reach)
    lo3[: len(lo)], hi3[: len(hi)] = lo - (hi - lo), hi + (hi - lo)
    if np.any(p < lo3) or np.any(p > hi3):
        raise ValueError(f"position {tuple(round(float(x), 6) for x in p)} is far outside the domain")
    m = float(np.abs(q).max())
    if not 1e-9 < m <= 1e3:
        raise ValueError("the rotation is not a rotation (its quaternion is zero or huge)")
    q = q / m
    return p, q / float(np.sqrt(q @ q))


def _finite_vector(value, n: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{what}: {brief(value)} is not {n} numbers") from None
    if arr.shape != (n,):
        raise ValueError(f"{what}: {brief(value)} is not {n} numbers")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: {brief(tuple(arr.tolist()))} is not finite")
    return arr


def checked_setting(value):
    """A parameter's value as a request carries it, before the scene's own rules check it: a
    bool, a short text, a finite number, or a short list of finite numbers (a vector, a range)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        if len(value) > 100:
            raise ValueError(f"{brief(value)} is too long")
        return value
    if isinstance(value, (int, np.integer)):
        return int(checked_number(value, -1e15, 1e15))
    if isinstance(value, (float, np.floating)):
        return checked_number(value, -1e15, 1e15)
    if isinstance(value, (tuple, list, np.ndarray)) and 0 < len(value) <= 4:
        return [checked_number(x, -1e15, 1e15) for x in value]
    raise ValueError(f"{brief(value)} is not a number, a vector or a choice")


def brief(value, limit: int = 40) -> str:
    """A value in an error message: short, whatever a browser sent."""
    try:
        text = repr(value)
    except ValueError:  # an int past Python's digit limit for text
        return "a number too long to show"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"
