"""The viewer's control panels: one `Controls` per panel (on `server.gui` for everyone, or on one
presenter's `client.gui`), and `Panels`, the set of them that the simulation thread keeps in sync.

Callbacks only ask for something (a parameter, a flag, a command) through `Commands` (commands.py),
the small protocol the Viewer implements; the Viewer's simulation thread does it. Values set by code
(client None) are ignored, so syncing one panel from another cannot loop. Each control's check of
what a browser sends, and the refusals, are control_checks.py's.
"""

from __future__ import annotations

import numpy as np

from flowsim_core import QUALITY_LEVELS, WATER_SPECS, lookup_param

from .auto_quality import VIEWER_QUALITY_LEVELS
from .bounds import AUTO_FRACTION, AUTO_RANGE
from .commands import Commands
from .control_checks import CheckedPanel, shown
from .data import DISPLAY_RANGES, WATER_DISPLAYS, DisplaySettings, Requester, SceneInfo
from .panels import Panels as Panels  # where the other modules have always found it
from .sliders import (
    ANGLE_PARTS,
    OBSTACLE_SCALE,
    SEED_MAX,
    VECTOR_PARTS,
    SliderSpec,
    checked_bool,
    checked_choice,
    checked_number,
    checked_pose,
    checked_range,
    checked_seed,
    compose_angles,
    compose_vector,
    nice_step,
    range_keys,
    round_up,
    slider_value,
    sliders_for,
    spacing_of,
    vector_angle,
)

DT_KEYS = ("water.dt", "scene.dt")  # the dt sliders: auto dt sets dt instead
DEFAULT_DISPLAY = DisplaySettings()  # what a panel shows for a stored setting it cannot


class Controls(CheckedPanel):
    """One control panel and its obstacle gizmos. `gui` and `scene_api` are server-wide (open
    classroom) or one presenter client's (`client` then set).

    Every value a browser sends is checked here, whatever its widget allows (a browser can send
    NaN, 1e30, a string for a number, a name that is not among a dropdown's options): a value
    refused is not acted on, its sender is told why, and the control shows the value in force
    again. Every number control holds a float, so that viser's cast of what a browser sends
    (`type(value)(sent)`) cannot make an int too large for msgpack, which viser would echo to
    every other browser and close each of them with it."""

    def __init__(self, viewer: Commands, gui, scene_api, client=None):
        super().__init__(viewer)
        self.gui = gui
        self.scene_api = scene_api
        self.client = client
        self._folders: list = []
        self._sliders: dict[int, tuple[SliderSpec, object]] = {}
        self._bounds: dict[int, tuple[float, float]] = {}  # id(slider) -> its (min, max)
        self._angles: dict[int, float] = {}  # id(angle slider) -> the angle it last showed
        self._gizmos: dict[int, object] = {}
        self._info: SceneInfo | None = None
        self._seed = 0  # the Seed field's value in force: what Reset uses
        self._mesh: str | None = None  # the Mesh dropdown's
        self._obstacle: str | None = None  # the Obstacle dropdown's
        self._scale = 1.0  # the Scale slider's
        self.play_button = None
        self.record_button = None
        self.obstacle_select = None
        self.auto_box = None
        self.method_select = None

    @property
    def info(self) -> SceneInfo | None:
        """The scene the panel was last built for."""
        return self._info

    # -- building --------------------------------------------------------------------------------

    def build(self, info: SceneInfo) -> None:
        with self.lock:
            self.remove()
            self._info = info
            self._seed = int(info.seed)
            v, gui = self.viewer, self.gui
            sim_folder = gui.add_folder("Simulation", order=1)
            self._folders.append(sim_folder)
            with sim_folder:
                names = list(v.scene_names) + ([] if info.name in v.scene_names else [info.source])
                current = info.name if info.name in v.scene_names else info.source
                scene = gui.add_dropdown("Scene", names, initial_value=current)
                self._on_value(scene, lambda x: checked_choice(x, names),
                               lambda x, client: v.requests.switch(x, Requester(self, client)), lambda: current)
                quality = gui.add_dropdown("Quality", VIEWER_QUALITY_LEVELS, initial_value=info.quality,
                                           hint=quality_hint(info.scene))
                self._on_value(quality, lambda x: checked_choice(x, VIEWER_QUALITY_LEVELS),
                               lambda x, client: v.requests.quality(x, Requester(self, client)), lambda: info.quality)
                self.play_button = gui.add_button("Pause" if v.playing else "Play", icon=None)
                self.play_button.on_click(lambda e: v.requests.play(not v.playing))
                step = gui.add_button("Step")
                step.on_click(lambda e: v.requests.step())
                seed = gui.add_number("Seed", float(self._seed), min=0, max=SEED_MAX, step=1)
                self._on_value(seed, checked_seed, lambda x, client: setattr(self, "_seed", x),
                               lambda: float(self._seed))
                reset = gui.add_button("Reset")
                reset.on_click(lambda e: v.requests.reset(self._seed, Requester(self, e.client)))
                self.auto_box = gui.add_checkbox(
                    "Auto dt", v.auto_dt, hint=f"each step dt = {AUTO_FRACTION} × the stability bound at the fastest "
                    f"particle's speed, within {AUTO_RANGE:g}× of the scene's dt either way")
                self._on_value(self.auto_box, checked_bool, lambda x, client: v.requests.auto_dt(x), lambda: v.auto_dt)
            par = gui.add_folder("Parameters", order=2)
            self._folders.append(par)
            self._sliders = {}
            self._bounds = {}
            self._angles = {}
            with par:
                methods = WATER_SPECS.get("method")
                if info.scene.water is not None and methods is not None and methods.choices:
                    choices = tuple(methods.choices)
                    self.method_select = gui.add_dropdown(
                        "Water method", choices, initial_value=lookup_param(info.scene, "water.method"),
                        hint="paper: the behavioural rules (a)-(d); pbf: Position Based Fluids (Macklin & Müller "
                             "2013). The scene resets.")
                    self._on_value(self.method_select, lambda x: checked_choice(x, choices),
                                   lambda x, client: v.requests.param("water.method", x, Requester(self, client, info.gen),
                                                                     reset=True),
                                   lambda: lookup_param(v.scene, "water.method"))
                for spec in sliders_for(info.scene):
                    self._add_slider(spec, info)
                self.show_auto_dt(v.auto_dt)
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

    def _add_slider(self, spec: SliderSpec, info: SceneInfo) -> None:
        scene = info.scene
        v0 = lookup_param(scene, spec.key)
        value = slider_value(spec, scene)
        if spec.part == "range":
            hi0 = value[1]
            # a range of zeros (a circulation may be 0) takes its Slider's top
            lo, hi = 0.0, round_up(2 * hi0) if hi0 > 0 else spec.bounds(hi0, scene)[1]
            handle = self.gui.add_multi_slider(
                spec.label, lo, hi, nice_step(2 * hi0), value, min_range=nice_step(2 * hi0),
                hint=spec.hint or None,
            )
        else:
            if spec.part in VECTOR_PARTS:
                base = np.linalg.norm(np.asarray(v0, dtype=float))
            else:  # a per_spacing slider's range is in spacings, as its value
                base = value if spec.part == "per_spacing" else v0
            lo, hi, step = spec.bounds(float(base), scene)
            if spec.part == "int":  # whole numbers, held as floats (the class's docstring)
                lo, hi, step = float(int(lo)), float(int(hi)), float(int(step))
                value = float(min(max(value, lo), hi))
            else:
                lo, hi = min(lo, value), max(hi, value)
            handle = self.gui.add_slider(spec.label, lo, hi, step, value, hint=spec.hint or None)
        self._sliders[id(handle)] = (spec, handle)
        self._bounds[id(handle)] = (lo, hi)
        if spec.part in ANGLE_PARTS:
            self._angles[id(handle)] = value

        def check(x, lo=lo, hi=hi):
            if spec.part == "range":
                return checked_range(x, lo, hi)
            return checked_number(x, lo, hi, integer=spec.part == "int")

        # the session this slider was built for: a value it sends once another scene runs is refused
        self._on_value(handle, check, lambda x, client: self._slider_moved(spec, handle, x, Requester(self, client, info.gen)),
                       lambda: self._value_to_show(spec, handle, self.viewer.scene))

    def _value_to_show(self, spec: SliderSpec, handle, scene):
        """Slider `handle`'s value for `scene`; an angle the vector has not (a zero wind's, a
        vertical wind's azimuth) stays as the slider last showed it."""
        if spec.part in ANGLE_PARTS:
            angle = vector_angle(spec.part, lookup_param(scene, spec.key))
            if angle is None:
                return self._angles.get(id(handle), 0.0)
            self._angles[id(handle)] = angle
            return angle
        return slider_value(spec, scene)

    def _slider_moved(self, spec: SliderSpec, handle, value, requester: Requester) -> None:
        """Slider `handle` of `spec` moved to `value` (checked)."""
        v = self.viewer
        if spec.part in VECTOR_PARTS:
            def part(name):
                s, h = next((s, h) for s, h in self._sliders.values() if s.key == spec.key and s.part == name)
                if h is handle:
                    return value
                try:  # another slider of the vector, as it shows now
                    return checked_number(h.value, *self._bounds[id(h)])
                except (ValueError, TypeError):
                    return self._value_to_show(s, h, v.scene)

            parts = {s.part for s, _ in self._sliders.values() if s.key == spec.key}
            if spec.part in ANGLE_PARTS:  # kept while the vector has no such angle (a zero wind)
                self._angles[id(handle)] = float(value)
            has_direction = "direction" in parts
            mag = part("magnitude")
            old = lookup_param(v.scene, spec.key)
            if set(ANGLE_PARTS) <= parts:
                v.requests.param(spec.key, compose_angles(float(mag), float(part("azimuth")),
                                                         float(part("elevation"))), requester)
            elif not has_direction:  # no direction slider: keep the scene's direction
                arr = np.asarray(old, dtype=float)
                n = np.linalg.norm(arr)
                unit = arr / n if n > 0 else np.eye(len(arr))[1] * -1
                v.requests.param(spec.key, list(unit * float(mag)), requester)
            else:
                v.requests.param(spec.key, compose_vector(spec.key, float(mag), float(part("direction")), old), requester)
        elif spec.part == "range":
            v.requests.param(range_keys(spec.key)[2], tuple(value), requester)
        elif spec.part == "int":
            v.requests.param(spec.key, int(value), requester)
        elif spec.part == "per_spacing":
            v.requests.param(spec.key, float(value) * spacing_of(spec, v.scene), requester)
        else:
            v.requests.param(spec.key, float(value), requester)

    def _display_controls(self, info: SceneInfo) -> None:
        v, gui, d = self.viewer, self.gui, self.viewer.display
        models = info.models

        def toggle(label, attr):
            box = gui.add_checkbox(label, bool(getattr(d, attr)))
            self._on_value(box, checked_bool, lambda x, client: v.set_display(attr, x), lambda: bool(getattr(d, attr)))

        def number(label, attr, step, integer=False):
            lo, hi = DISPLAY_RANGES[attr]
            handle = gui.add_slider(label, lo, hi, step, shown(getattr(d, attr), lo, hi, getattr(DEFAULT_DISPLAY, attr)))
            self._on_value(handle, lambda x: checked_number(x, lo, hi, integer=integer),
                           lambda x, client: v.set_display(attr, x), lambda: shown(getattr(d, attr), lo, hi, lo))

        if "water" in models:
            if info.dimension == 3:
                water = gui.add_dropdown("Water display", WATER_DISPLAYS, initial_value=d.water_display,
                                         hint="surface: a mesh built from the particles (points where none can be "
                                              "built: spray alone); points: the particles; both")
                self._on_value(water, lambda x: checked_choice(x, WATER_DISPLAYS),
                               lambda x, client: v.set_display("water_display", x), lambda: d.water_display)
            toggle("Particles", "particles")
            if info.dimension == 2:
                toggle("Trails", "trails")
                number("Trail length (frames)", "trail_length", 1.0, integer=True)
            number("Point size (× spacing)", "point_scale", 0.1)
        if info.has_eddies:
            toggle("Eddies", "eddies")
        if "smoke" in models:
            toggle("Smoke", "smoke")
            if info.dimension == 3:
                toggle("Density slice", "density_slice")
        if "fire" in models:
            toggle("Fire", "fire")
        if info.dimension == 3 and ("smoke" in models or "fire" in models):
            number("Splats (smoke and fire)", "splat_budget", 1000.0, integer=True)
        toggle("Obstacles", "obstacles")
        toggle("Gizmos", "gizmos")
        toggle("Walls", "walls")

    def _obstacle_controls(self, info: SceneInfo) -> None:
        v, gui = self.viewer, self.gui
        meshes = list(v.mesh_choices())
        if meshes:
            self._mesh = meshes[0]
            pick = gui.add_dropdown("Mesh", meshes, initial_value=meshes[0])
            self._on_value(pick, lambda x: checked_choice(x, meshes),
                           lambda x, client: setattr(self, "_mesh", x), lambda: self._mesh)
            add = gui.add_button("Add mesh")
            add.on_click(lambda e: v.requests.add_asset(self._mesh, e.client))
        upload = gui.add_upload_button("Upload mesh (STL, OBJ, PLY, GLB)",
                                       hint="placed at the domain's centre; drag it with the gizmo")
        upload.on_upload(lambda e: v.requests.add_upload(e.target.value.name, e.target.value.content, e.client))
        labels = self._obstacle_labels(v.obstacle_list()) or ["(none)"]
        self._obstacle = labels[0]
        self.obstacle_select = gui.add_dropdown("Obstacle", labels, initial_value=labels[0])
        self._on_value(self.obstacle_select, lambda x: checked_choice(x, self._obstacle_options()),
                       lambda x, client: setattr(self, "_obstacle", x), lambda: self._obstacle)
        lo, hi, step = OBSTACLE_SCALE
        self._scale = 1.0
        scale = gui.add_slider("Scale (×)", lo, hi, step, 1.0, hint="relative to its size when added; no rebuild")
        self._on_value(scale, lambda x: checked_number(x, lo, hi), self._scale_moved, lambda: self._scale)
        remove = gui.add_button("Remove obstacle")
        remove.on_click(lambda e: self._selected() is not None and v.requests.remove(self._selected(), Requester(self, e.client)))
        self.sync_gizmos(v.obstacle_list())

    def _scale_moved(self, factor: float, client) -> None:
        self._scale = factor
        uid = self._selected()
        if uid is not None:
            self.viewer.requests.scale(uid, factor, Requester(self, client))

    def _obstacle_options(self) -> list[str]:
        options = getattr(self.obstacle_select, "options", None)
        return list(options) if options is not None else []

    @staticmethod
    def _obstacle_labels(obstacles) -> list[str]:
        return [f"{o.uid}: {o.label}" for o in obstacles]

    def _selected(self) -> int | None:
        """The uid of the obstacle chosen in the Obstacle dropdown (its value in force)."""
        text = self._obstacle
        if text is None:
            return None
        head = text.split(":", 1)[0]
        return int(head) if head.isdigit() and len(head) < 12 else None

    # -- syncing from the simulation --------------------------------------------------------------

    def show_param(self, key: str, scene) -> None:
        """Show the scene's current value of `key` on this panel's sliders (and dropdowns)."""
        with self.lock:
            if key == "water.method" and self.method_select is not None:
                try:
                    self.method_select.value = lookup_param(scene, key)
                except RuntimeError:
                    pass
            for spec, handle in self._sliders.values():
                if spec.key == key or (spec.part == "range" and key in range_keys(spec.key)):
                    try:
                        handle.value = self._value_to_show(spec, handle, scene)
                    except Exception:  # a removed handle during a rebuild: the rebuild shows it
                        pass

    def show_playing(self, playing: bool) -> None:
        with self.lock:
            if self.play_button is not None:
                try:
                    self.play_button.label = "Pause" if playing else "Play"
                except RuntimeError:
                    pass

    def show_auto_dt(self, on: bool) -> None:
        """The Auto dt box, and the dt slider disabled while auto dt sets dt."""
        with self.lock:
            try:
                if self.auto_box is not None:
                    self.auto_box.value = on
                for spec, handle in self._sliders.values():
                    if spec.key in DT_KEYS:
                        handle.disabled = on
            except RuntimeError:
                pass

    def show_recording(self, recording: bool) -> None:
        with self.lock:
            if self.record_button is not None:
                try:
                    self.record_button.label = "Stop recording" if recording else "Record"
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
                    gizmo = self._gizmos.pop(uid)
                    self._forget_checks(gizmo)
                    gizmo.remove()
            for uid, o in want.items():
                if uid not in self._gizmos:
                    self._gizmos[uid] = self._make_gizmo(o, info)
            if self.obstacle_select is not None:
                labels = self._obstacle_labels(obstacles) or ["(none)"]
                if self._obstacle not in labels:
                    self._obstacle = labels[-1]
                try:
                    self.obstacle_select.options = labels
                    if self.obstacle_select.value != self._obstacle:
                        self.obstacle_select.value = self._obstacle
                except RuntimeError:
                    pass

    def _make_gizmo(self, o, info: SceneInfo):
        v = self.viewer
        two_d = info.dimension == 2
        size = 0.2 * info.min_extent
        gizmo = self.scene_api.add_transform_controls(
            f"/gizmos/{o.uid}", scale=size, depth_test=False, opacity=0.9,
            active_axes=(True, True, not two_d), disable_sliders=two_d,
            position=tuple(o.position), wxyz=tuple(o.wxyz), visible=v.display.gizmos,
        )

        def check(pose, uid=o.uid):
            """(position, wxyz) as a browser sends them -> (position, unit wxyz), or ValueError."""
            try:
                return checked_pose(pose[0], pose[1], info.lower, info.upper)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"obstacle {uid}: {exc}") from None

        def moved(event, uid=o.uid):
            if event.client is None:
                return
            try:
                position, wxyz = check((event.target.position, event.target.wxyz))
            except ValueError as exc:
                v.notify(event.client, "Refused", str(exc), "red", auto_close=10)
                view = next((ob for ob in v.obstacle_list() if ob.uid == uid), None)
                if view is not None:
                    self.move_gizmo(uid, view.position, view.wxyz)
                return
            v.requests.pose(uid, position, wxyz, Requester(self, event.client))

        gizmo.on_update(moved)
        self._register_check(gizmo, check)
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
            self._forget_checks()
            self._sliders = {}
            self._bounds = {}
            self._angles = {}
            self.play_button = None
            self.record_button = None
            self.obstacle_select = None
            self.auto_box = None
            self.method_select = None


def quality_hint(scene) -> str:
    """The Quality control's hint: what each level changes in this scene."""
    if not scene.quality:
        return "this scene names no quality levels: draft and accurate are balanced, the scene as written"
    levels = [f"{q}: {', '.join(scene.quality[q]) or 'as written'}" for q in QUALITY_LEVELS
              if q in scene.quality]
    return ("Reloads the scene. auto: the ladder of settings from the chart, the most accurate that keeps up "
            "with real time (the Live panel says which and why); balanced: the scene as written; " + "; ".join(levels))
