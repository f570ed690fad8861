"""Parameter specifications: every setting has a unit, a type and a range, checked once.

A `Spec` describes one parameter. `coerce` turns a raw value (from a TOML scene, a `--set` on the
command line or a viewer slider) into a checked Python value, or raises `ParamError` with a
one-line message that names the parameter and says what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

# Physical bounds shared by the models' specs. Each keeps every product a step forms (speed * dt,
# g * dt^2, omega * radius, coordinates squared) far inside float64's range, and is far beyond what
# a scene of these models can need; a setting past one is refused, never run.
MAX_COORDINATE = 1e6  # m: |any position a scene sets| (1000 km)
MAX_SPEED = 1e4  # m/s: |any velocity a scene sets| (10 km/s, 30 times the speed of sound in air)
MAX_ACCELERATION = 1e3  # m/s^2: |gravity| (100 g)
MAX_ANGULAR_SPEED = 1e4  # rad/s: |omega| of an eddy (1600 turns a second)
INTEGRATORS = ("extrapolated", "midpoint")  # the second-order steps through an eddy field (MODEL.md §2.3)
MIN_DT = 1e-6  # s: the shortest time step or clock (below it a run of any length covers no time)
MAX_AMOUNT = 1e12  # smoke: an amount or a particle's density (their ratio counts particles)


class ParamError(ValueError):
    """A setting is missing, of the wrong type, not finite or out of its range."""


def brief(value: Any, limit: int = 60) -> str:
    """repr(value), cut to `limit` characters, so that an error message stays one short line whatever
    was typed (an integer past Python's 4300-digit repr limit is described instead)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(math.log10(abs(value))) + 1} digits"
    if isinstance(value, (list, tuple)) and len(value) > 8:
        return f"a list of {len(value)} items"
    return short(repr(value), limit)


def short(text: str, limit: int = 60) -> str:
    """text, cut to `limit` characters by leaving out its middle (a name or a path typed by a user,
    in an error message: its start and its end, the file's name, are what tell it)."""
    if len(text) <= limit:
        return text
    head = (limit - 3) // 2
    return text[:head] + "..." + text[len(text) - (limit - 3 - head):]


@dataclass(frozen=True)
class Spec:
    """One parameter: `kind` is "float", "int", "bool", "str", "vector", "list" (of strings),
    "table" (a sub-table) or "tables" (a TOML array of tables); tables are checked by their owner."""

    kind: str
    unit: str
    doc: str
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # True: the value must be strictly above `lo`
    norm_hi: float | None = None  # vectors: the largest magnitude |v| (lo/hi bound each component)
    choices: tuple[str, ...] | None = None
    required: bool = False

    def coerce(self, key: str, value: Any, dimension: int | None = None) -> Any:
        if self.kind == "float":
            return self._number(key, value, float)
        if self.kind == "int":
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            return self._number(key, value, int)
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"{key}: expected true or false, got {brief(value)}")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParamError(f"{key}: expected a string, got {brief(value)}")
            if self.choices is not None and value not in self.choices:
                raise ParamError(f"{key}: {brief(value)} is not one of {', '.join(self.choices)}")
            return value
        if self.kind == "vector":
            if not isinstance(value, (list, tuple)):
                raise ParamError(f"{key}: expected a list of {dimension or 'D'} numbers, got {brief(value)}")
            if dimension is not None and len(value) != dimension:
                raise ParamError(f"{key}: expected {dimension} components for a {dimension}D scene, got {len(value)}")
            if dimension is None and len(value) > 3:
                raise ParamError(f"{key}: expected at most 3 components, got {len(value)}")
            out = tuple(self._number(f"{key}[{i}]", v, float) for i, v in enumerate(value))
            if self.norm_hi is not None:
                norm = math.hypot(*out)
                if norm > self.norm_hi:
                    raise ParamError(f"{key}: |{key.rsplit('.', 1)[-1]}| = {norm:.4g} {self.unit} is out of range "
                                     f"(must be <= {self.norm_hi:g} {self.unit})")
            return out
        if self.kind == "list":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ParamError(f"{key}: expected a list of strings, got {brief(value)}")
            if self.choices is not None:
                for v in value:
                    if v not in self.choices:
                        raise ParamError(f"{key}: {brief(v)} is not one of {', '.join(self.choices)}")
            return tuple(value)
        if self.kind == "table":
            if not isinstance(value, dict):
                raise ParamError(f"{key}: expected a table ([{key}]), got {brief(value)}")
            return value
        if self.kind == "tables":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
                raise ParamError(f"{key}: expected an array of tables ([[{key}]]), got {brief(value)}")
            return tuple(value)
        raise AssertionError(self.kind)

    def _number(self, key: str, value: Any, kind: type) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{key}: expected a number ({self.unit}), got {brief(value)}")
        if kind is int and not isinstance(value, int):
            raise ParamError(f"{key}: expected a whole number, got {brief(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ParamError(f"{key}: must be finite, got {value!r}")
        if kind is float and isinstance(value, int):
            try:
                value = float(value)
            except OverflowError:  # an integer beyond float64's range
                raise ParamError(f"{key}: {brief(value)} is out of range (too large for a number)") from None
        value = kind(value)
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            sign = ">" if self.lo_open else ">="
            raise ParamError(f"{key}: {brief(value)} is out of range (must be {sign} {self.lo} {self.unit})".rstrip())
        if self.hi is not None and value > self.hi:
            raise ParamError(f"{key}: {brief(value)} is out of range (must be <= {self.hi} {self.unit})".rstrip())
        return value


def check_section(
    section: str, raw: dict, specs: dict[str, Spec], dimension: int | None = None
) -> dict[str, Any]:
    """Check every key of one TOML table against its specs; fill in defaults.

    Unknown keys are errors, not silently ignored: a typo in a scene or a `--set` must be seen.
    """
    if not isinstance(raw, dict):
        raise ParamError(f"{section}: expected a table, got {brief(raw)}")
    for key in raw:
        if key not in specs:
            raise ParamError(f"{section}.{short(str(key))}: unknown parameter (known: {', '.join(sorted(specs))})")
    out: dict[str, Any] = {}
    for key, spec in specs.items():
        if key in raw:
            out[key] = spec.coerce(f"{section}.{key}", raw[key], dimension)
        elif spec.required:
            raise ParamError(f"{section}.{key}: missing ({spec.doc})")
        else:
            out[key] = spec.default
    return out


def split_structured(section: str, raw: dict, specs: dict[str, Spec], dimension: int = 2) -> tuple[dict, dict]:
    """Split a table into its scalar keys (checked here by check_section) and its table/tables keys
    (returned as they are, for the owner's from_table to check).

    For tables that nest sub-tables and arrays of tables (smoke, fire and their eddies).
    """
    if not isinstance(raw, dict):
        raise ParamError(f"{section}: expected a table, got {brief(raw)}")
    flat: dict[str, Any] = {}
    nested: dict[str, Any] = {}
    for key, value in raw.items():
        spec = specs.get(key)
        if spec is not None and spec.kind == "table":
            if not isinstance(value, dict):
                raise ParamError(f"{section}.{key}: expected a table ([{section}.{key}]), got {brief(value)}")
            nested[key] = value
        elif spec is not None and spec.kind == "tables":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
                raise ParamError(f"{section}.{key}: expected an array of tables ([[{section}.{key}]]), got {brief(value)}")
            nested[key] = tuple(value)
        else:
            flat[key] = value
    scalar_specs = {k: s for k, s in specs.items() if s.kind not in ("table", "tables")}
    return check_section(section, flat, scalar_specs, dimension), nested


def check_eddy_table(section: str, raw: dict, specs: dict[str, Spec], dimension: int, reference_dt: float | None,
                     box, box_specs: dict[str, Spec], given, given_specs: dict[str, Spec]) -> dict[str, Any]:
    """An eddies table (the plane's eddies or 3D rings) checked: its scalar keys by `specs`, its
    [[spawn]] boxes as `box`es and its [[fixed]] ones as `given`; `reference_dt` is the parent
    table's clock, used when the table sets none. The keyword arguments of its parameters' class."""
    v, nested = split_structured(section, raw, specs, dimension)
    if "reference_dt" not in raw and reference_dt is not None:
        v["reference_dt"] = reference_dt
    v["spawn"] = tuple(box(**check_box(f"{section}.spawn[{k}]", t, box_specs, dimension))
                       for k, t in enumerate(nested.get("spawn", ())))
    v["fixed"] = tuple(given(**check_section(f"{section}.fixed[{k}]", t, given_specs, dimension))
                       for k, t in enumerate(nested.get("fixed", ())))
    return v


# a box's two corners, as every [[...]] box table (a block, an emitter, a spawn box) gives them
BOX_CORNER_SPECS = {
    "lower": Spec("vector", "m", "lower corner", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "upper": Spec("vector", "m", "upper corner", required=True, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
}


def check_box(section: str, raw: dict, specs: dict[str, Spec], dimension: int = 2) -> dict:
    """check_section for a table with a `lower` and an `upper` corner, which must be in that order
    on every axis (a source, a spawn box, a block, the domain)."""
    v = check_section(section, raw, specs, dimension)
    if any(hi <= lo for lo, hi in zip(v["lower"], v["upper"])):
        raise ParamError(f"{section}: upper {v['upper']} must exceed lower {v['lower']} on every axis")
    return v
