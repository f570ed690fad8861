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
tables first, so they are checked by exactly the same rules.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .domain import Domain
from .params import ParamError, Spec, check_section
from .water import WaterParams

SCENE_SPECS = {
    "name": Spec("str", "", "the scene's name, as on the command line", required=True),
    "title": Spec("str", "", "one line for listings", default=""),
    "description": Spec("str", "", "what the scene shows", default=""),
    "dimension": Spec("int", "", "2 (the plane z = 0) or 3", required=True, lo=2, hi=3),
    "models": Spec("list", "", "the models the scene runs", required=True, choices=("water", "smoke", "fire")),
    "steps": Spec("int", "steps", "default length of `flowsim run`", default=500, lo=1, hi=10_000_000),
    "save_every": Spec("int", "steps", "default frame interval of `flowsim run`", default=10, lo=1, hi=1_000_000),
    "seed": Spec("int", "", "default random seed", default=0, lo=0, hi=2**63 - 1),
    "dt": Spec("float", "s", "time step of a scene without water (water has its own, water.dt)",
               default=None, lo=0.0, lo_open=True, hi=1.0),
}

QUALITY_LEVELS = ("draft", "balanced", "accurate")

OBSTACLE_SPECS = {
    "mesh": Spec("str", "", "mesh file, relative to assets/ (or absolute)", required=True),
    "translate": Spec("vector", "m", "position of the mesh's origin", default=None),
    "rotate": Spec("vector", "deg", "rotation about x, y, z (2D: about z only)", default=None),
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

    def with_overrides(self, overrides: list[str]) -> Scene:
        raw = copy.deepcopy(self.raw)
        for item in overrides:
            apply_override(raw, item)
        return scene_from_tables(raw)


def list_scenes() -> list[Scene]:
    return [load_scene(p.stem) for p in sorted(scene_dir().glob("*.toml"))]


def scene_names() -> list[str]:
    return sorted(p.stem for p in scene_dir().glob("*.toml"))


def load_scene(name: str, overrides: list[str] | tuple[str, ...] = (), quality: str = "balanced") -> Scene:
    """Load a scene by name (a file of assets/scenes/) or by path, apply its `quality` level's
    overrides, then the caller's `key=value` overrides (which win)."""
    path = Path(name)
    if not (path.suffix == ".toml" and path.exists()):
        path = scene_dir() / f"{name}.toml"
        if not path.exists():
            raise ParamError(f"unknown scene {name!r} (known: {', '.join(scene_names())})")
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParamError(f"{path}: cannot read the scene ({exc})") from None
    for item in (*quality_overrides(raw, quality), *overrides):
        apply_override(raw, item)
    return scene_from_tables(raw)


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
    """A `--set` value: a TOML literal (1.5, [0, -9.81], true, "x"), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(raw: dict, item: str) -> None:
    """Apply one `key=value`: the key is a dotted path into the tables, array items by index
    (`water.alpha`, `obstacle.0.translate`, `water.emitter.1.velocity`)."""
    if "=" not in item:
        raise ParamError(f"--set {item!r}: expected key=value")
    key, _, text = item.partition("=")
    parts = key.strip().split(".")
    if not all(parts):
        raise ParamError(f"--set {item!r}: the key {key!r} is malformed")
    node: Any = raw
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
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
    node[last] = parse_value(text.strip())  # unknown keys are refused by the table's own check


def scene_from_tables(raw: dict) -> Scene:
    known = {"scene", "domain", "water", "obstacle", "quality", *_model_tables()}
    for key in raw:
        if key not in known:
            raise ParamError(f"{key}: unknown table (known: {', '.join(sorted(known))})")
    meta = check_section("scene", raw.get("scene", {}), SCENE_SPECS)
    dim = meta["dimension"]
    domain = Domain.from_table(raw.get("domain", {}), dim)
    water = None
    if "water" in meta["models"]:
        water = WaterParams.from_table(raw.get("water", {}), dim)
    elif "water" in raw:
        raise ParamError("water: the scene has a [water] table but 'water' is not in scene.models")
    obstacles = []
    for k, table in enumerate(raw.get("obstacle", [])):
        v = check_section(f"obstacle[{k}]", table, OBSTACLE_SPECS)
        translate = Spec("vector", "m", "").coerce(f"obstacle[{k}].translate", v["translate"] or [0.0] * dim, dim)
        rotate = v["rotate"] or (0.0, 0.0, 0.0)
        rotate = Spec("vector", "deg", "").coerce(f"obstacle[{k}].rotate", rotate, 3)
        obstacles.append(ObstacleSpec(v["mesh"], translate, rotate, v["scale"]))
    models_params = {}
    for table, parse in _model_tables().items():
        if table in raw and not _needed(table, meta["models"]):
            raise ParamError(f"{table}: the scene has a [{table}] table but does not run the model (scene.models)")
        if _needed(table, meta["models"]):
            models_params[table] = parse(raw.get(table, {}))
    if water is None and meta["dt"] is None:
        raise ParamError("scene.dt: missing (a scene without water sets its time step here, in s)")
    return Scene(
        name=meta["name"], title=meta["title"], description=meta["description"], dimension=dim,
        models=meta["models"], steps=meta["steps"], save_every=meta["save_every"], seed=meta["seed"], dt=meta["dt"],
        domain=domain, water=water, obstacles=tuple(obstacles), models_params=models_params,
        raw=copy.deepcopy(raw), quality=_quality_table(raw),
    )


def _model_tables() -> dict:
    """Tables of the smoke and fire models: name -> parser(raw_table). Each nests its own
    [<table>.eddies] table (the flame has its own eddy arrangement, MODEL.md §3)."""
    from .density import DensityParams
    from .fire import FireParams
    from .smoke import SmokeParams

    return {"smoke": SmokeParams.from_table, "fire": FireParams.from_table, "image": DensityParams.from_table}


def _needed(table: str, models: tuple[str, ...]) -> bool:
    if table == "image":
        return "smoke" in models or "fire" in models
    return table in models
