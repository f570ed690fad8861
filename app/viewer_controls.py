"""The viewer's control panel: one `Controls` per panel (on `server.gui` for everyone, or on one
presenter's `client.gui`). Callbacks only ask the Viewer for something (a parameter, a flag, a
command); the Viewer's simulation thread does it. Values set by code (client None) are ignored, so
syncing one panel from another cannot loop.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from flowsim_core.guard import lookup_param

if TYPE_CHECKING:
    from .viewer import SceneInfo, Viewer

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb")


# ------------------------------------------------------------------------------------------------
# parameter sliders: a safe range around the scene's own value, the unit in the label


@dataclass(frozen=True)
class SliderSpec:
    """One slider. `key` is the scene parameter set live (`Simulation.set_param`); `part` picks a
    view of a vector parameter ("magnitude", "direction" in degrees) or "int"; `bounds(v0, scene)`
    gives (lo, hi, step) from the scene's own value v0."""

    key: str
    label: str
    bounds: Callable
    part: str = ""
    hint: str = ""


def _scaled(lo_factor, hi_factor, floor_hi=0.0):
    def bounds(v0, scene):
        hi = max(hi_factor * v0, floor_hi)
        return lo_factor * v0, hi, _nice_step(hi)
    return bounds


def _fixed(lo, hi, step):
    return lambda v0, scene: (lo, hi, step)


def _nice_step(span: float) -> float:
    """A round step giving about 200 positions over `span`."""
    if not span > 0:
        return 1e-3
    raw = span / 200.0
    p = 10 ** math.floor(math.log10(raw))
    return min((m * p for m in (1, 2, 5, 10) if m * p >= raw), default=raw)


def _radius_bounds(v0, scene):
    h = scene.water.spacing
    lo = max(1.1 * h, scene.water.pressure_radius or 0.0)
    hi = max(1.5 * v0, 2.0 * h)
    return lo, hi, _nice_step(hi - lo)


def _budget_bounds(v0, scene):
    return max(100, int(v0 // 10)), int(2 * v0), max(1, int(round(_nice_step(2 * v0))))


def _vector_bounds(lo, hi_floor, factor):
    def bounds(v0, scene):
        hi = max(hi_floor, factor * v0)
        return lo, hi, _nice_step(hi - lo)
    return bounds


WATER_SLIDERS = (
    SliderSpec("water.alpha", "α pressure (m³/s²)", _scaled(0.0, 4.0), hint="rule (a): repulsion strength"),
    SliderSpec("water.beta", "β viscosity (per clock)", _fixed(0.0, 1.0, 0.01), hint="rule (c): pull toward the neighbours' velocity"),
    SliderSpec("water.radius", "R perception (m)", _radius_bounds, hint="radius of the neighbourhood C"),
    SliderSpec("water.gamma", "γ weight decay (1)", _fixed(0.0, 10.0, 0.1), hint="w(r) = exp(-γ r / R)"),
    SliderSpec("water.gravity", "|g| gravity (m/s²)", _vector_bounds(0.0, 20.0, 2.0), part="magnitude"),
    SliderSpec("water.gravity", "g direction (° from −y)", _fixed(-180.0, 180.0, 1.0), part="direction"),
    SliderSpec("water.dt", "dt time step (s)", lambda v0, s: (v0 / 4, 2 * v0, _nice_step(2 * v0)), hint="beyond about 2x the scene's dt the flow can blow up (the guard rolls it back)"),
    SliderSpec("water.budget", "water budget (particles)", _budget_bounds, part="int", hint="emitters pause at it"),
)


def eddy_sliders(prefix: str) -> tuple[SliderSpec, ...]:
    return (
        SliderSpec(f"{prefix}.wind", "wind speed (m/s)", _vector_bounds(0.0, 2.0, 3.0), part="magnitude"),
        SliderSpec(f"{prefix}.wind", "wind direction (° from +x)", _fixed(-180.0, 180.0, 1.0), part="direction"),
        SliderSpec(f"{prefix}.spawn_rate", "eddy spawn rate (per clock)", _scaled(0.0, 4.0, 1.0)),
        SliderSpec(f"{prefix}.radius_min", "eddy radius range (m)", lambda v0, s: (0.0, 1.0, 0.01), part="range"),
        SliderSpec(f"{prefix}.decay", "eddy decay (strength kept per clock)", _fixed(0.9, 1.0, 0.001)),
    )


SMOKE_SLIDERS = (
    SliderSpec("smoke.dissipation", "smoke dissipation λ (per clock)", _fixed(0.0, 0.2, 0.001)),
    SliderSpec("smoke.max_particles", "smoke budget (particles)", _budget_bounds, part="int"),
)

STEP_SLIDERS = (  # the time step of a scene without water
    SliderSpec("scene.dt", "dt time step (s)", lambda v0, s: (v0 / 4, 2 * v0, _nice_step(2 * v0))),
)

FIRE_SLIDERS = (
    SliderSpec("fire.buoyancy", "fire buoyancy (m/s² per pressure)", _scaled(0.0, 4.0, 1.0)),
    SliderSpec("fire.max_particles", "fire budget (particles)", _budget_bounds, part="int"),
)


def _raw_has_parent(scene, key: str) -> bool:
    """set_param walks the scene's tables: every table above the key must be in the file."""
    node = scene.raw
    for part in key.split(".")[:-1]:
        if not isinstance(node, dict) or not isinstance(node.get(part), dict):
            return False
        node = node[part]
    return True


def sliders_for(scene) -> list[SliderSpec]:
    """The sliders of the models this scene uses, and only those."""
    specs = list(WATER_SLIDERS) if scene.water is not None else []
    for prefix in ("smoke.eddies", "fire.eddies", "eddies"):
        specs += eddy_sliders(prefix)
    specs += SMOKE_SLIDERS + FIRE_SLIDERS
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


def compose_vector(key: str, magnitude: float, direction_deg: float, dimension: int, old) -> list[float]:
    a = math.radians(direction_deg)
    if key.endswith("gravity"):
        xy = (magnitude * math.sin(a), -magnitude * math.cos(a))
    else:
        xy = (magnitude * math.cos(a), magnitude * math.sin(a))
    out = [xy[0], xy[1]]
    if len(old) == 3:
        out.append(0.0)
    return out


def slider_value(spec: SliderSpec, scene):
    v = lookup_param(scene, spec.key)
    if spec.part == "magnitude":
        return float(np.linalg.norm(np.asarray(v, dtype=float)))
    if spec.part == "direction":
        return gravity_direction(v) if spec.key.endswith("gravity") else vector_parts(v)[1]
    if spec.part == "range":
        prefix = spec.key.rsplit(".", 1)[0]
        return (float(v), float(lookup_param(scene, prefix + ".radius_max")))
    if spec.part == "int":
        return int(v)
    return float(v)


# ------------------------------------------------------------------------------------------------
# the panel


class Controls:
    """One control panel and its obstacle gizmos. `gui` and `scene_api` are server-wide (open
    classroom) or one presenter client's (`client` then set)."""

    def __init__(self, viewer: "Viewer", gui, scene_api, client=None):
        self.viewer = viewer
        self.gui = gui
        self.scene_api = scene_api
        self.client = client
        self.lock = threading.RLock()
        self._folders: list = []
        self._sliders: dict[int, tuple[SliderSpec, object]] = {}
        self._gizmos: dict[int, object] = {}
        self._info: "SceneInfo | None" = None
        self.play_button = None
        self.obstacle_select = None

    # -- building --------------------------------------------------------------------------------

    def build(self, info: "SceneInfo") -> None:
        with self.lock:
            self.remove()
            self._info = info
            v, gui = self.viewer, self.gui
            sim_folder = gui.add_folder("Simulation", order=1)
            self._folders.append(sim_folder)
            with sim_folder:
                names = list(v.scene_names) + ([] if info.name in v.scene_names else [info.source])
                scene = gui.add_dropdown("Scene", names, initial_value=info.name if info.name in v.scene_names else info.source)
                scene.on_update(lambda e: e.client is not None and v.request_switch(e.target.value, self))
                self.play_button = gui.add_button("Pause" if v.playing else "Play", icon=None)
                self.play_button.on_click(lambda e: v.request_play(not v.playing))
                step = gui.add_button("Step")
                step.on_click(lambda e: v.request_step())
                seed = gui.add_number("Seed", int(info.seed), min=0, step=1)
                reset = gui.add_button("Reset")
                reset.on_click(lambda e: v.request_reset(int(seed.value)))
            par = gui.add_folder("Parameters", order=2)
            self._folders.append(par)
            self._sliders = {}
            with par:
                for spec in sliders_for(info.scene):
                    self._add_slider(spec, info)
            disp = gui.add_folder("Display", order=3, expand_by_default=False)
            self._folders.append(disp)
            with disp:
                self._display_controls(info)
            obs = gui.add_folder("Obstacles", order=4, expand_by_default=False)
            self._folders.append(obs)
            with obs:
                self._obstacle_controls(info)
            cap = gui.add_folder("Capture", order=5, expand_by_default=False)
            self._folders.append(cap)
            with cap:
                rec = gui.add_button("Record" if not v.recording else "Stop recording")
                rec.on_click(lambda e: v.toggle_record(e.client))
                self.record_button = rec
                snap = gui.add_button("Snapshot")
                snap.on_click(lambda e: v.snapshot(e.client))

    def _add_slider(self, spec: SliderSpec, info: "SceneInfo") -> None:
        scene = info.scene
        v0 = lookup_param(scene, spec.key)
        value = slider_value(spec, scene)
        if spec.part == "range":
            hi0 = value[1]
            handle = self.gui.add_multi_slider(
                spec.label, 0.0, _round_up(2 * hi0), _nice_step(2 * hi0), value, min_range=_nice_step(2 * hi0),
                hint=spec.hint or None,
            )
        else:
            base = np.linalg.norm(np.asarray(v0, dtype=float)) if spec.part in ("magnitude", "direction") else v0
            lo, hi, step = spec.bounds(float(base), scene)
            if spec.part == "int":
                lo, hi, step = int(lo), int(hi), int(step)
                value = int(min(max(value, lo), hi))
            else:
                lo, hi = min(lo, value), max(hi, value)
            handle = self.gui.add_slider(spec.label, lo, hi, step, value, hint=spec.hint or None)
        self._sliders[id(handle)] = (spec, handle)
        handle.on_update(lambda e, spec=spec: e.client is not None and self._slider_moved(spec, e.target))

    def _slider_moved(self, spec: SliderSpec, handle) -> None:
        v = self.viewer
        if spec.part in ("magnitude", "direction"):
            mag = next(h.value for s, h in self._sliders.values() if s.key == spec.key and s.part == "magnitude")
            dirs = [h.value for s, h in self._sliders.values() if s.key == spec.key and s.part == "direction"]
            old = lookup_param(v.scene, spec.key)
            if not dirs:  # no direction slider: keep the scene's direction
                arr = np.asarray(old, dtype=float)
                n = np.linalg.norm(arr)
                unit = arr / n if n > 0 else np.eye(len(arr))[1] * -1
                v.request_param(spec.key, list(unit * float(mag)), self)
            else:
                v.request_param(spec.key, compose_vector(spec.key, float(mag), float(dirs[0]), len(old), old), self)
        elif spec.part == "range":
            prefix = spec.key.rsplit(".", 1)[0]
            lo, hi = (float(x) for x in handle.value)
            v.request_param(prefix + ".radius_range", (lo, hi), self)
        elif spec.part == "int":
            v.request_param(spec.key, int(handle.value), self)
        else:
            v.request_param(spec.key, float(handle.value), self)

    def _display_controls(self, info: "SceneInfo") -> None:
        v, gui, d = self.viewer, self.gui, self.viewer.display
        models = info.models

        def toggle(label, attr):
            box = gui.add_checkbox(label, getattr(d, attr))
            box.on_update(lambda e: e.client is not None and v.set_display(attr, bool(e.target.value)))

        if "water" in models:
            toggle("Particles", "particles")
            if info.dimension == 2:
                toggle("Trails", "trails")
                length = gui.add_slider("Trail length (frames)", 1, 120, 1, int(d.trail_length))
                length.on_update(lambda e: e.client is not None and v.set_display("trail_length", float(e.target.value)))
            size = gui.add_slider("Point size (× spacing)", 0.2, 3.0, 0.1, float(d.point_scale))
            size.on_update(lambda e: e.client is not None and v.set_display("point_scale", float(e.target.value)))
        if info.has_eddies:
            toggle("Eddies", "eddies")
        if "smoke" in models:
            toggle("Smoke", "smoke")
        if "fire" in models:
            toggle("Fire", "fire")
        toggle("Obstacles", "obstacles")
        toggle("Gizmos", "gizmos")
        toggle("Walls", "walls")

    def _obstacle_controls(self, info: "SceneInfo") -> None:
        v, gui = self.viewer, self.gui
        meshes = v.mesh_choices()
        if meshes:
            pick = gui.add_dropdown("Mesh", meshes, initial_value=meshes[0])
            add = gui.add_button("Add mesh")
            add.on_click(lambda e: v.request_add_asset(pick.value, e.client))
        upload = gui.add_upload_button("Upload mesh (STL, OBJ, PLY, GLB)", hint="placed at the domain's centre; drag it with the gizmo")
        upload.on_upload(lambda e: v.request_add_upload(e.target.value.name, e.target.value.content, e.client))
        labels = self._obstacle_labels(v.obstacle_list())
        self.obstacle_select = gui.add_dropdown("Obstacle", labels or ["(none)"], initial_value=(labels or ["(none)"])[0])
        scale = gui.add_slider("Scale (×)", 0.5, 1.5, 0.01, 1.0, hint="relative to its size when added; no rebuild")
        scale.on_update(lambda e: e.client is not None and self._selected() is not None
                        and v.request_scale(self._selected(), float(e.target.value), self))
        remove = gui.add_button("Remove obstacle")
        remove.on_click(lambda e: self._selected() is not None and v.request_remove(self._selected()))
        self.sync_gizmos(v.obstacle_list())

    @staticmethod
    def _obstacle_labels(obstacles) -> list[str]:
        return [f"{o.uid}: {o.label}" for o in obstacles]

    def _selected(self) -> int | None:
        if self.obstacle_select is None:
            return None
        text = str(self.obstacle_select.value)
        head = text.split(":", 1)[0]
        return int(head) if head.isdigit() else None

    # -- syncing from the simulation --------------------------------------------------------------

    def show_param(self, key: str, scene) -> None:
        """Show the scene's current value of `key` on this panel's sliders."""
        with self.lock:
            for spec, handle in self._sliders.values():
                if spec.key == key or (spec.part == "range" and key.rsplit(".", 1)[0] == spec.key.rsplit(".", 1)[0]):
                    try:
                        handle.value = slider_value(spec, scene)
                    except Exception:  # a removed handle during a rebuild: the rebuild shows it
                        pass

    def show_playing(self, playing: bool) -> None:
        with self.lock:
            if self.play_button is not None:
                try:
                    self.play_button.label = "Pause" if playing else "Play"
                except RuntimeError:
                    pass

    def show_recording(self, recording: bool) -> None:
        with self.lock:
            button = getattr(self, "record_button", None)
            if button is not None:
                try:
                    button.label = "Stop recording" if recording else "Record"
                except RuntimeError:
                    pass

    def sync_gizmos(self, obstacles) -> None:
        """One transform gizmo per obstacle, at its pose; the obstacle dropdown lists them."""
        with self.lock:
            info = self._info
            if info is None:
                return
            want = {o.uid: o for o in obstacles}
            for uid in list(self._gizmos):
                if uid not in want:
                    self._gizmos.pop(uid).remove()
            for uid, o in want.items():
                if uid not in self._gizmos:
                    self._gizmos[uid] = self._make_gizmo(o, info)
            if self.obstacle_select is not None:
                labels = self._obstacle_labels(obstacles) or ["(none)"]
                try:
                    self.obstacle_select.options = labels
                    if self.obstacle_select.value not in labels:
                        self.obstacle_select.value = labels[-1]
                except RuntimeError:
                    pass

    def _make_gizmo(self, o, info: "SceneInfo"):
        v = self.viewer
        two_d = info.dimension == 2
        size = 0.2 * info.min_extent
        gizmo = self.scene_api.add_transform_controls(
            f"/gizmos/{o.uid}", scale=size, depth_test=False, opacity=0.9,
            active_axes=(True, True, not two_d), disable_sliders=two_d,
            position=tuple(o.position), wxyz=tuple(o.wxyz), visible=v.display.gizmos,
        )

        def moved(event, uid=o.uid):
            if event.client is None:
                return
            v.request_pose(uid, np.asarray(event.target.position, dtype=float),
                           np.asarray(event.target.wxyz, dtype=float), self)

        gizmo.on_update(moved)
        return gizmo

    def show_gizmos(self, visible: bool) -> None:
        with self.lock:
            for gizmo in self._gizmos.values():
                try:
                    gizmo.visible = visible
                except RuntimeError:
                    pass

    def move_gizmo(self, uid: int, position, wxyz) -> None:
        with self.lock:
            gizmo = self._gizmos.get(uid)
            if gizmo is not None:
                try:
                    gizmo.position = tuple(position)
                    gizmo.wxyz = tuple(wxyz)
                except RuntimeError:
                    pass

    def remove(self) -> None:
        with self.lock:
            for folder in self._folders:
                try:
                    folder.remove()
                except Exception:
                    pass
            self._folders = []
            for gizmo in self._gizmos.values():
                try:
                    gizmo.remove()
                except Exception:
                    pass
            self._gizmos = {}
            self._sliders = {}
            self.play_button = None
            self.obstacle_select = None


def _round_up(x: float) -> float:
    step = _nice_step(x) * 10
    return math.ceil(x / step) * step if step > 0 else x
