"""The models' registry (flowsim_core/models.py) and one setting changed live (Scene.with_value,
which Simulation.set_param calls): each registered model runs through it, and a setting is checked
once and gives the very scene that rebuilding the scene from its tables gives."""

from __future__ import annotations

import numpy as np
import pytest

from flowsim_core import MODELS, ParamError, Simulation, load_scene, lookup_param
from flowsim_core import scenes as scenes_module
from flowsim_core.guard import model_states
from flowsim_core.params import Spec
from flowsim_core.scenes import SCENE_SPECS
from flowsim_core.water_params import WATER_SPECS

# one shipped scene per model the registry holds (and PBF, water's second method)
SCENE_OF = {"water": ("dam-break-2d", "balanced"), "smoke": ("chimney", "balanced"), "fire": ("flame", "balanced")}


def test_the_registry_names_the_models_a_scene_may_run_and_water_s_methods():
    assert SCENE_SPECS["models"].choices == tuple(e.name for e in MODELS)
    assert set(SCENE_OF) == {e.name for e in MODELS}  # a new model needs a scene here
    water = next(e for e in MODELS if e.name == "water")
    assert tuple(m.name for m in water.methods) == WATER_SPECS["method"].choices


@pytest.mark.parametrize("entry", MODELS, ids=lambda e: e.name)
def test_each_model_s_state_holds_its_registered_arrays_and_its_sliders_name_its_settings(entry):
    name, quality = SCENE_OF[entry.name]
    sim = Simulation(load_scene(name, quality=quality))
    for _ in range(3):
        sim.step()
    state = getattr(sim, entry.name)
    n = state.positions.shape[0]
    assert n > 0
    for array in entry.state_arrays + entry.speed_arrays:  # one row per particle
        assert getattr(state, array).shape[0] == n
    for array in entry.speed_arrays:
        assert getattr(state, array).shape == state.positions.shape
    assert entry.name in {n for n, _, _ in model_states(sim)}  # the guard checks it
    positions, snap = state.positions.copy(), sim.snapshot()
    sim.step()
    sim.restore(snap)
    np.testing.assert_array_equal(getattr(sim, entry.name).positions, positions)
    methods = entry.methods or (None,)
    for method in methods:
        scene = sim.scene if method is None else sim.scene.with_value(f"{entry.name}.method", method.name)
        for slider in entry.sliders_for(entry.params_of(scene)):
            assert lookup_param(scene, slider.key) is not None, slider.key


# -- one setting ----------------------------------------------------------------------------------
# (scene, key, value): each sets one setting of a model's table; some of them also move another
# that the table leaves unset (water's reference_dt follows dt; the eddies' clock follows their
# table's reference_dt; a pressure_radius makes the pressure form contact)
SETTINGS = [
    ("dam-break-2d", "water.alpha", 0.05),
    ("dam-break-2d", "water.gravity", [1.0, -9.0]),
    ("dam-break-2d", "water.dt", 1e-4),
    ("dam-break-2d", "water.budget", 5000.0),
    ("dam-break-2d", "water.method", "pbf"),
    ("dam-break-2d", "water.pbf_iterations", 7),
    ("dam-break-2d", "water.pbf_xsph", 0.2),
    ("channel-circle", "water.pressure_radius", 0.03),
    ("channel-circle", "water.radius", 0.05),
    ("chimney", "smoke.reference_dt", 0.05),
    ("chimney", "smoke.eddies.wind", (0.3, 0.1)),
    ("chimney", "smoke.eddies.decay", np.float32(0.95)),
    ("chimney", "scene.dt", 0.02),
    ("flame", "fire.buoyancy", 0.3),
    ("flame", "fire.eddies.spawn_rate", 0.5),
    ("flame", "image.ramp", "grey"),
]


def _literal(value) -> str:
    """`value` as a `--set` writes it (TOML)."""
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(repr(float(v)) for v in value) + "]"
    return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)


@pytest.mark.parametrize("name, key, value", SETTINGS, ids=lambda v: str(v))
def test_one_setting_gives_the_scene_its_tables_give(name, key, value):
    """Against the scene built again from its tables with the setting as a `--set` (the path every
    scene file takes): equal in every field, its tables included."""
    scene = load_scene(name)
    rebuilt = scene.with_overrides([f"{key}={_literal(value)}"])
    assert rebuilt != scene
    assert scene.with_value(key, value) == rebuilt


def test_the_derived_settings_follow_as_a_scene_file_has_them():
    """The rules the equality above covers, stated: where a table leaves them unset."""
    water = load_scene("dam-break-2d")
    assert "reference_dt" not in water.raw["water"]
    assert water.with_value("water.dt", 1e-4).water.reference_dt == 1e-4
    smoke = load_scene("chimney")
    assert "reference_dt" not in smoke.raw["smoke"]["eddies"]
    assert smoke.with_value("smoke.reference_dt", 0.05).models_params["smoke"].eddies.reference_dt == 0.05
    assert load_scene("channel-circle").with_value("water.pressure_radius", 0.03).water.pressure == "contact"


def test_a_setting_is_checked_once_and_the_scene_is_not_rebuilt(monkeypatch):
    sim = Simulation(load_scene("dam-break-2d"))
    calls = []
    real = Spec.coerce

    def counted(self, key, value, dimension=None):
        calls.append(key)
        return real(self, key, value, dimension)

    def rebuilt(raw):
        raise AssertionError("the scene was rebuilt from its tables")

    monkeypatch.setattr(Spec, "coerce", counted)
    monkeypatch.setattr(scenes_module, "scene_from_tables", rebuilt)
    sim.set_param("water.alpha", 0.05)
    assert calls == ["water.alpha"] and sim.scene.water.alpha == 0.05
    calls.clear()
    sim.set_param("water.gravity", (0.0, -5.0))
    assert calls == ["water.gravity"] and sim.scene.water.gravity == (0.0, -5.0)


@pytest.mark.parametrize("name, key, value", [
    ("dam-break-2d", "water.alpha", 1e30),  # past its Spec's range
    ("dam-break-2d", "water.alpha", float("nan")),
    ("dam-break-2d", "water.beta", "a lot"),
    ("dam-break-2d", "water.radius", 0.001),  # below the spacing (WaterParams.checked)
    ("dam-break-2d", "water.pbf_iterations", 2.5),
    ("dam-break-2d", "water.method", "sph"),
    ("dam-break-2d", "water.gravity", [0.0, -9.81, 0.0]),  # a 2D scene's gravity has 2 components
    ("dam-break-2d", "water.alpah", 1.0),
    ("dam-break-2d", "water.block.0.velocity", [1e9, 0.0]),  # over the scene's speed limit
    ("chimney", "smoke.eddies.wind", [5e6, 0.0]),  # over the scene's speed limit (check_speeds)
    ("chimney", "smoke.particle_density", 0.01),  # below remove_below (SmokeParams.checked)
    ("flame", "fire.fuel_lower", [5.0, 5.0]),  # above fuel_upper
    ("flame", "fire.eddies.omega_min", 1e3),  # above omega_max (EddyParams.checked)
    ("chimney", "fire.buoyancy", 1.0),  # a model the scene does not run
])
def test_a_refused_setting_says_what_the_tables_say_and_changes_nothing(name, key, value):
    scene = load_scene(name)
    before = repr(scene)
    with pytest.raises(ParamError) as rebuilt:
        scene.with_overrides([f"{key}={_literal(value)}"])
    with pytest.raises(ParamError) as live:
        scene.with_value(key, value)
    assert str(live.value) == str(rebuilt.value)
    assert repr(scene) == before
