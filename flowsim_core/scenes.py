"""Scenes are data: one TOML file per scene in `assets/scenes/`, naming meshes in `assets/meshes/`.

A scene file has the tables
  [scene]      name, title, description, dimension (2 or 3), models, steps, save_every
  [domain]     the box (flowsim_core.domain)
  [water]      the fluid particles (flowsim_core.water), with [[water.block]], [[water.emitter]],
               [[water.sink]]
  [[obstacle]] mesh (path relative to assets/), translate (m), rotate (degrees), scale (1)
  [quality]    optional: `draft` and `accurate`, each a list of `key=value` overrides that move the
               scene along its speed-against-accuracy front (count, dt, method); `balanced` is the
               scene as written (the viewer's Quality control, `flowsim run --quality`)
and, for smoke and fire scenes, [smoke] and [fire] (flowsim_core.smoke, .fire), each with its
[<table>.eddies] field (flowsim_core.eddies), and [image] (flowsim_core.density). Every parameter is checked against its
`Spec` (unit, type, range) when the scene loads; `--set key=value` overrides are applied to the raw
tables first, so they are checked by exactly the same rules. The models' tables, and the models a
scene may run, are the registry's (flowsim_core.models).
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import models
from .domain import Domain
from .params import MAX_COORDINATE, MIN_DT, ParamError, Spec, brief, check_section, short
from .water_params import WaterParams

MAX_SCENE_BYTES = 1 << 20  # a scene file is a page of TOML; a bigger one is not a scene
MAX_OBSTACLES = 100  # [[obstacle]] tables: each builds a distance grid when the scene starts

SCENE_SPECS = {
    "name": Spec("str", "", "the scene's name, as on the command line", required=True),
    "title": Spec("str", "", "one line for listings", default=""),
    "description": Spec("str", "", "what the scene shows", default=""),
    "dimension": Spec("int", "", "2 (the plane z = 0) or 3", required=True, lo=2, hi=3),
    "models": Spec("list", "", "the models the scene runs", required=True, choices=models.MODEL_NAMES),
    "steps": Spec("int", "steps", "default length of `flowsim run`", default=500, lo=1, hi=10_000_000),
    "save_every": Spec("int", "steps", "default frame interval of `flowsim run`", default=10, lo=1, hi=1_000_000),
    "seed": Spec("int", "", "default random seed", default=0, lo=0, hi=2**63 - 1),
    "dt": Spec("float", "s", "time step of a scene without water (water has its own, water.dt)",
               default=None, lo=MIN_DT, hi=1.0),
}

QUALITY_LEVELS = ("draft", "balanced", "accurate")

OBSTACLE_SPECS = {
    "mesh": Spec("str", "", "mesh file, relative to assets/ (or absolute)", required=True),
    "translate": Spec("vector", "m", "position of the mesh's origin", default=None, lo=-MAX_COORDINATE, hi=MAX_COORDINATE),
    "rotate": Spec("vector", "deg", "rotation about x, y, z (2D: about z only)", default=None, lo=-1e4, hi=1e4),
    "scale": Spec("float", "1", "uniform scale", default=1.0, lo=0.0, lo_open=True, hi=1e4),
}


def assets_root() -> Path:
    """The assets folder: the installed package `flowsim_assets`, which is `assets/` in a checkout."""
    return Path(str(resources.files("flowsim_assets")))


def scene_dir() -> Path:
    return assets_root() / "scenes"


@dataclass(frozen=True)
class ObstacleSpec:
    mesh: str
    translate: tuple[float, ...]
    rotate: tuple[float, ...]
    scale: float

    def path(self) -> Path:
        p = Path(self.mesh)
        return p if p.is_absolute() else assets_root() / p


@dataclass(frozen=True)
class Scene:
    name: str
    title: str
    description: str
    dimension: int
    models: tuple[str, ...]
    steps: int
    save_every: int
    seed: int
    dt: float | None
    domain: Domain
    water: WaterParams | None
    obstacles: tuple[ObstacleSpec, ...]
    models_params: dict[str, Any] = field(default_factory=dict)  # smoke, fire, eddies, ...
    raw: dict = field(default_factory=dict)  # the checked tables, overrides applied
    quality: dict[str, tuple[str, ...]] = field(default_factory=dict)  # level -> its overrides

    @property
    def time_step(self) -> float:
        """s: the step every model of the scene takes: the water's dt where it has water, else scene.dt."""
        dt = self.water.dt if self.water is not None else self.dt
        assert dt is not None  # scene_from_tables refuses a scene with neither
        return dt

    def with_overrides(self, overrides: list[str]) -> Scene:
        raw = copy.deepcopy(self.raw)
        for item in overrides:
            apply_override(raw, item)
        return scene_from_tables(raw)

    def with_value(self, key: str, value: Any) -> Scene:
        """The scene with one parameter set (`water.alpha`, `smoke.eddies.wind`, `scene.dt`, ...),
        by the same rules as the scene file: a Python value (text is read as a `--set` value is).

        A setting of a model's table (or of a table nested in it) is checked once, by its Spec, and
        replaces that table's frozen parameters alone (their `replaced`, which keeps the rules that
        tie it to the table's other settings), then the scene's speed limit is checked; any other
        key (an obstacle's, an emitter's, the domain's) rebuilds the scene from its tables. Raises
        ParamError; this scene is never changed."""
        if not isinstance(key, str):
            raise ParamError(f"no parameter {brief(key)}")
        key, value = key.strip(), _plain(value)
        scene = self._with_setting(key, value)
        if scene is not None:
            return scene
        raw = copy.deepcopy(self.raw)
        set_value(raw, key, value)
        return scene_from_tables(raw)

    def _with_setting(self, key: str, value: Any) -> Scene | None:
        """with_value's one-setting path; None where `key` is not a setting of a model's table that
        the scene's file holds (with_value then rebuilds, and says what is wrong)."""
        parts = key.split(".")
        table = parts[0]
        if len(parts) < 2 or not isinstance(self.raw.get(table), dict):
            return None
        models_params = dict(self.models_params)  # a new dict, as after any change of a setting
        if key == "scene.dt":
            scene = replace(self, dt=SCENE_SPECS["dt"].coerce(key, value), models_params=models_params)
        else:
            entry = next((e for e in models.MODELS if e.name == table), None)
            params = entry.params_of(self) if entry is not None else self.models_params.get(table)
            if params is None:
                return None
            params = _replaced(params, table, parts[1:], value, self.raw[table], self.dimension)
            if params is None:
                return None
            held = {}
            if entry is not None and entry.scene_field is not None:
                held[entry.scene_field] = params
            else:
                models_params[table] = params
            scene = replace(self, models_params=models_params, **held)
        check_speeds(scene.domain, scene.time_step, scene.water, models_params)
        return replace(scene, raw=_with_raw(self.raw, parts, value))


def list_scenes() -> list[Scene]:
    return [load_scene(name) for name in scene_names()]


def scene_names() -> list[str]:
    return sorted(p.stem for p in scene_dir().glob("*.toml"))


def load_scene(name: str, overrides: list[str] | tuple[str, ...] = (), quality: str = "balanced") -> Scene:
    """Load a scene by name (a file of assets/scenes/) or by path, apply its `quality` level's
    overrides, then the caller's `key=value` overrides (which win)."""
    path = Path(name)
    if not (path.suffix == ".toml" and _exists(path)):
        path = scene_dir() / f"{name}.toml"
        if not _exists(path):
            raise ParamError(f"unknown scene {brief(name)} (known: {', '.join(scene_names())})")
    raw = _read_scene(path)
    for item in (*quality_overrides(raw, quality), *overrides):
        apply_override(raw, item)
    return scene_from_tables(raw)


def _exists(path: Path) -> bool:
    try:
        return path.exists()
    except (OSError, ValueError):  # a name too long for the file system, a NUL byte
        return False


def _read_scene(path: Path) -> dict:
    """The tables of a scene file: a regular file (never a folder, a pipe or a device, which could
    block) of at most MAX_SCENE_BYTES, of UTF-8 TOML. Raises ParamError naming the file."""
    where = short(str(path))
    try:
        if not path.is_file():
            raise ParamError(f"{where}: not a scene file (a folder, a device or a pipe)")
        size = path.stat().st_size
        if size > MAX_SCENE_BYTES:
            raise ParamError(f"{where}: {size} bytes is too big for a scene file (at most {MAX_SCENE_BYTES})")
        with open(path, "rb") as f:
            data = f.read(MAX_SCENE_BYTES + 1)
        if len(data) > MAX_SCENE_BYTES:  # grown since stat
            raise ParamError(f"{where}: too big for a scene file (at most {MAX_SCENE_BYTES} bytes)")
        return tomllib.loads(data.decode("utf-8"))
    except ParamError:
        raise
    # ValueError: an integer past Python's 4300 digits; RecursionError: arrays nested too deep
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ParamError(f"{where}: cannot read the scene ({_toml_failure(exc)})") from None


def quality_overrides(raw: dict, level: str) -> tuple[str, ...]:
    """The overrides of quality `level` in a scene's raw tables (none for "balanced")."""
    if level not in QUALITY_LEVELS:
        raise ParamError(f"quality: unknown level {level!r} (known: {', '.join(QUALITY_LEVELS)})")
    return _quality_table(raw).get(level, ())


def _quality_table(raw: dict) -> dict[str, tuple[str, ...]]:
    table = raw.get("quality", {})
    if not isinstance(table, dict):
        raise ParamError("quality: expected a table of levels")
    out = {}
    for level, items in table.items():
        if level not in QUALITY_LEVELS or level == "balanced":
            raise ParamError(f"quality.{level}: unknown level (a scene sets draft and accurate; balanced is the scene)")
        if not isinstance(items, list) or not all(isinstance(i, str) and "=" in i for i in items):
            raise ParamError(f"quality.{level}: expected a list of \"key=value\" overrides")
        out[level] = tuple(items)
    return out


def parse_value(text: str) -> Any:
    """A `--set` value: a TOML literal (1.5, [0, -9.81], true, "x"), else a bare string.

    Raises ParamError for a literal TOML cannot hold (an integer past 4300 digits, arrays nested
    past Python's recursion limit)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except (ValueError, RecursionError) as exc:
        raise ParamError(f"cannot read the value ({_toml_failure(exc)})") from None


def _toml_failure(exc: Exception) -> str:
    """Why tomllib could not hold a value, in one short line."""
    if isinstance(exc, RecursionError):
        return "arrays or tables nested too deep"
    if "4300 digits" in str(exc):  # Python's limit on int(str)
        return "an integer of more than 4300 digits"
    return short(" ".join(str(exc).split()), 120)


def apply_override(raw: dict, item: str) -> None:
    """Apply one `key=value`: the key is a dotted path into the tables, array items by index
    (`water.alpha`, `obstacle.0.translate`, `water.emitter.1.velocity`)."""
    if "=" not in item:
        raise ParamError(f"--set {brief(item)}: expected key=value")
    key, _, text = item.partition("=")
    key = key.strip()
    node, last = _parent_table(raw, key, item)
    try:
        node[last] = parse_value(text.strip())  # unknown keys are refused by the table's own check
    except ParamError as exc:
        raise ParamError(f"--set {key}: {exc}") from None


def set_value(raw: dict, key: str, value: Any) -> None:
    """apply_override with a value instead of its text."""
    node, last = _parent_table(raw, key, key)
    node[last] = value  # unknown keys are refused by the table's own check


def _parent_table(raw: dict, key: str, item: str) -> tuple[dict, str]:
    """The table of `raw` that holds dotted `key`, and the key's last part (`item`: what was asked
    for, in the messages)."""
    parts = key.split(".")
    if not all(parts) or len(key) > 200:
        raise ParamError(f"--set {brief(item)}: the key {brief(key)} is malformed")
    node: Any = raw
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            # ASCII digits only: int() also reads other scripts' digits, and isdigit() passes '²'
            if not (part.isascii() and part.isdigit()) or int(part) >= len(node):
                raise ParamError(f"--set {key}: {where} has no item {part} (it has {len(node)})")
            node = node[int(part)]
        elif isinstance(node, dict) and part in node and isinstance(node[part], (dict, list)):
            node = node[part]
        else:
            raise ParamError(f"--set {key}: unknown parameter {where!r}")
    last = parts[-1]
    if isinstance(node, list):
        raise ParamError(f"--set {key}: name a key of one item, e.g. {key}.0.<key>")
    if not isinstance(node, dict):
        raise ParamError(f"--set {key}: unknown parameter")
    return node, last


PLAIN_KINDS = ("float", "int", "bool", "str", "vector")  # a Spec's kinds that one value sets


def _replaced(params, section: str, parts: list[str], value: Any, raw: dict, dimension: int):
    """`params` (a table's checked parameters, `raw` its table) with the setting at `parts` set to
    `value`, checked by its Spec, a vector as one of the scene's `dimension` (as its file's tables
    are read); None where `parts` is not a plain setting of it."""
    specs = getattr(params, "SPECS", None)
    spec = None if specs is None else specs.get(parts[0])
    if spec is None:
        return None
    name, rest = parts[0], parts[1:]
    if rest:  # a setting of a nested table ([smoke.eddies])
        inner = raw.get(name)
        if spec.kind != "table" or not isinstance(inner, dict):
            return None
        child = _replaced(getattr(params, name), f"{section}.{name}", rest, value, inner, dimension)
        return None if child is None else params.replaced(raw, section, **{name: child})
    if spec.kind not in PLAIN_KINDS:
        return None
    checked = spec.coerce(f"{section}.{name}", value, dimension)
    return params.replaced(raw, section, **{name: checked})


def _with_raw(raw: dict, parts: list[str], value: Any) -> dict:
    """`raw` with the setting at `parts` set: the tables along its path copied, the rest shared (a
    scene's tables are never changed in place)."""
    out = dict(raw)
    node = out
    for part in parts[:-1]:
        node[part] = dict(node[part])
        node = node[part]
    node[parts[-1]] = value
    return out


def _plain(value: Any, top: bool = True) -> Any:
    """A value as a scene's tables hold it, what a TOML literal of it reads as: Python numbers and
    booleans, a list for a vector; text is read as a `--set` value (parse_value), anything else is
    text."""
    if isinstance(value, str):
        return parse_value(value) if top else value
    if isinstance(value, bool):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v, top=False) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    return str(value)


def scene_from_tables(raw: dict) -> Scene:
    tables = models.tables()
    known = {"scene", "domain", "obstacle", "quality", *tables}
    for key in raw:
        if key not in known:
            raise ParamError(f"{key}: unknown table (known: {', '.join(sorted(known))})")
    meta = check_section("scene", raw.get("scene", {}), SCENE_SPECS)
    dim = meta["dimension"]
    domain = Domain.from_table(raw.get("domain", {}), dim)
    checked = {}  # table -> its checked parameters, for the tables the scene's models read
    for table, parse in tables.items():
        needed = models.table_needed(table, meta["models"])
        if table in raw and not needed:
            raise ParamError(f"{table}: the scene has a [{table}] table but does not run the model (scene.models)")
        if needed:
            checked[table] = parse(raw.get(table, {}), dim)
    held = {entry.scene_field: checked.pop(entry.name, None) for entry in models.MODELS if entry.scene_field}
    water = held.get("water")
    obstacles = []
    tables = raw.get("obstacle", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ParamError(f"obstacle: expected an array of tables ([[obstacle]]), got {brief(tables)}")
    if len(tables) > MAX_OBSTACLES:
        raise ParamError(f"obstacle: {len(tables)} obstacles, more than {MAX_OBSTACLES} (each builds a distance grid)")
    for k, table in enumerate(tables):
        v = check_section(f"obstacle[{k}]", table, OBSTACLE_SPECS)
        translate = OBSTACLE_SPECS["translate"].coerce(f"obstacle[{k}].translate", v["translate"] or [0.0] * dim, dim)
        rotate = v["rotate"] or (0.0, 0.0, 0.0)
        rotate = OBSTACLE_SPECS["rotate"].coerce(f"obstacle[{k}].rotate", rotate, 3)
        obstacles.append(ObstacleSpec(v["mesh"], translate, rotate, v["scale"]))
    if water is None and meta["dt"] is None:
        raise ParamError("scene.dt: missing (a scene without water sets its time step here, in s)")
    check_speeds(domain, water.dt if water is not None else meta["dt"], water, checked)
    return Scene(
        name=meta["name"], title=meta["title"], description=meta["description"], dimension=dim,
        models=meta["models"], steps=meta["steps"], save_every=meta["save_every"], seed=meta["seed"], dt=meta["dt"],
        domain=domain, obstacles=tuple(obstacles), models_params=checked,
        raw=copy.deepcopy(raw), quality=_quality_table(raw), **held,
    )


def speed_limit(domain: Domain, dt: float) -> float:
    """m/s: the domain's largest extent per step, the fastest any particle of the scene may go
    (check_speeds; a headless run that exceeds it has blown up)."""
    return max(hi - lo for lo, hi in zip(domain.lower, domain.upper)) / dt


def water_of(scene: Scene) -> WaterParams:
    """scene.water, for code that runs water scenes only: a ParamError names a scene without water."""
    if scene.water is None:
        raise ParamError(f"{scene.name}: the scene has no water")
    return scene.water


def check_speeds(domain: Domain, dt: float, water, models_params: dict) -> None:
    """The scene's speed limit: no speed it sets (a block's or an emitter's velocity, a wind, the
    fire's emit velocity, the fastest speed round an eddy's core) may carry a particle across the domain's
    largest extent L in one step, |v| dt <= L. No flow these models show needs more, and it keeps
    every path a step traces within the domain's scale."""
    extent = max(hi - lo for lo, hi in zip(domain.lower, domain.upper))
    limit = speed_limit(domain, dt)
    speeds = []  # (key, speed in m/s, what)
    if water is not None:
        for name, boxes in (("block", water.blocks), ("emitter", water.emitters)):
            speeds += [(f"water.{name}[{k}].velocity", math.hypot(*b.velocity), "|velocity|") for k, b in enumerate(boxes)]
    for table, params in models_params.items():
        eddies = getattr(params, "eddies", None)
        if eddies is not None:
            speeds.append((f"{table}.eddies.wind", math.hypot(*eddies.wind), "|wind|"))
            speeds += eddies.core_speeds(f"{table}.eddies")
        if getattr(params, "emit_velocity", None) is not None:
            speeds.append((f"{table}.emit_velocity", math.hypot(*params.emit_velocity), "|emit_velocity|"))
    for key, speed, what in speeds:
        if speed > limit:
            raise ParamError(f"{key}: {what} = {speed:.4g} m/s is over the scene's speed limit of {limit:.4g} m/s "
                             f"(it would cross the domain's {extent:.4g} m in one {dt:.4g} s step)")
