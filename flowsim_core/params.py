"""Parameter specifications: every setting has a unit, a type and a range, checked once.

A `Spec` describes one parameter. `coerce` turns a raw value (from a TOML scene, a `--set` on the
command line or a viewer slider) into a checked Python value, or raises `ParamError` with a
one-line message that names the parameter and says what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


class ParamError(ValueError):
    """A setting is missing, of the wrong type, not finite or out of its range."""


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
                raise ParamError(f"{key}: expected true or false, got {value!r}")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParamError(f"{key}: expected a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ParamError(f"{key}: {value!r} is not one of {', '.join(self.choices)}")
            return value
        if self.kind == "vector":
            if not isinstance(value, (list, tuple)):
                raise ParamError(f"{key}: expected a list of {dimension or 'D'} numbers, got {value!r}")
            if dimension is not None and len(value) != dimension:
                raise ParamError(f"{key}: expected {dimension} components for a {dimension}D scene, got {len(value)}")
            return tuple(self._number(f"{key}[{i}]", v, float) for i, v in enumerate(value))
        if self.kind == "list":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ParamError(f"{key}: expected a list of strings, got {value!r}")
            if self.choices is not None:
                for v in value:
                    if v not in self.choices:
                        raise ParamError(f"{key}: {v!r} is not one of {', '.join(self.choices)}")
            return tuple(value)
        if self.kind == "table":
            if not isinstance(value, dict):
                raise ParamError(f"{key}: expected a table ([{key}]), got {value!r}")
            return value
        if self.kind == "tables":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
                raise ParamError(f"{key}: expected an array of tables ([[{key}]]), got {value!r}")
            return tuple(value)
        raise AssertionError(self.kind)

    def _number(self, key: str, value: Any, kind: type) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{key}: expected a number ({self.unit}), got {value!r}")
        if kind is int and not isinstance(value, int):
            raise ParamError(f"{key}: expected a whole number, got {value!r}")
        if not math.isfinite(value):
            raise ParamError(f"{key}: must be finite, got {value!r}")
        value = kind(value)
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            sign = ">" if self.lo_open else ">="
            raise ParamError(f"{key}: {value!r} is out of range (must be {sign} {self.lo} {self.unit})".rstrip())
        if self.hi is not None and value > self.hi:
            raise ParamError(f"{key}: {value!r} is out of range (must be <= {self.hi} {self.unit})".rstrip())
        return value


def check_section(
    section: str, raw: dict, specs: dict[str, Spec], dimension: int | None = None
) -> dict[str, Any]:
    """Check every key of one TOML table against its specs; fill in defaults.

    Unknown keys are errors, not silently ignored: a typo in a scene or a `--set` must be seen.
    """
    if not isinstance(raw, dict):
        raise ParamError(f"{section}: expected a table, got {raw!r}")
    for key in raw:
        if key not in specs:
            raise ParamError(f"{section}.{key}: unknown parameter (known: {', '.join(sorted(specs))})")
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
        raise ParamError(f"{section}: expected a table, got {raw!r}")
    flat, nested = {}, {}
    for key, value in raw.items():
        spec = specs.get(key)
        if spec is not None and spec.kind == "table":
            if not isinstance(value, dict):
                raise ParamError(f"{section}.{key}: expected a table ([{section}.{key}]), got {value!r}")
            nested[key] = value
        elif spec is not None and spec.kind == "tables":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
                raise ParamError(f"{section}.{key}: expected an array of tables ([[{section}.{key}]]), got {value!r}")
            nested[key] = tuple(value)
        else:
            flat[key] = value
    scalar_specs = {k: s for k, s in specs.items() if s.kind not in ("table", "tables")}
    return check_section(section, flat, scalar_specs, dimension), nested


def check_box(section: str, raw: dict, specs: dict[str, Spec], dimension: int = 2) -> dict:
    """check_section for a table with a `lower` and an `upper` corner, which must be in that order
    on every axis (a source, a spawn box, a block, the domain)."""
    v = check_section(section, raw, specs, dimension)
    if any(hi <= lo for lo, hi in zip(v["lower"], v["upper"])):
        raise ParamError(f"{section}: upper {v['upper']} must exceed lower {v['lower']} on every axis")
    return v
