"""The parameter sliders (app/viewer/sliders.py): which a scene gets, their ranges, and the vector
parameters composed from a magnitude and a direction; and the checks of values as a browser sends
them."""

import math

import numpy as np
import pytest

from flowsim_app.viewer import sliders as sl
from flowsim_core import load_scene, lookup_param


def test_sliders_are_only_those_of_the_scene_and_contain_its_values():
    scene = load_scene("channel-circle")
    specs = sl.sliders_for(scene)
    keys = {s.key for s in specs}
    assert keys == {"water.alpha", "water.beta", "water.radius", "water.gamma", "water.gravity", "water.dt", "water.budget"}
    for spec in specs:
        assert "(" in spec.label and spec.label.endswith(")")  # the unit
        if spec.part in ("", "int"):
            lo, hi, step = spec.bounds(float(lookup_param(scene, spec.key)), scene)
            assert lo <= sl.slider_value(spec, scene) <= hi and step > 0
    r = next(s for s in specs if s.key == "water.radius")
    lo, hi, _ = r.bounds(scene.water.radius, scene)
    assert lo > scene.water.spacing  # R must exceed h


def test_gravity_sliders_compose_the_vector():
    scene = load_scene("stream-3d")
    mag = next(s for s in sl.sliders_for(scene) if s.key == "water.gravity" and s.part == "magnitude")
    direction = next(s for s in sl.sliders_for(scene) if s.key == "water.gravity" and s.part == "direction")
    g = sl.compose_vector("water.gravity", sl.slider_value(mag, scene), sl.slider_value(direction, scene),
                          scene.water.gravity)
    np.testing.assert_allclose(g, scene.water.gravity, atol=1e-9)
    wind = sl.compose_vector("smoke.eddies.wind", 2.0, 90.0, (0.0, 0.0))
    np.testing.assert_allclose(wind, (0.0, 2.0), atol=1e-12)


# values as a browser sends them: each check refuses with a ValueError saying why


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30, -1e30, 2**70, "1", [1.0], None, True,
                                 np.bool_(False), 10**5000], ids=lambda v: sl.brief(v, 20))
def test_a_number_must_be_a_finite_number_within_the_range(bad):
    with pytest.raises(ValueError):
        sl.checked_number(bad, 0.0, 10.0)


def test_a_number_within_the_range_is_taken_and_a_hair_past_an_end_is_that_end():
    assert sl.checked_number(np.float32(2.5), 0.0, 10.0) == 2.5 and sl.checked_number(3, 0.0, 10.0) == 3.0
    assert sl.checked_number(10.0 + 1e-12, 0.0, 10.0) == 10.0
    with pytest.raises(ValueError, match="whole"):
        sl.checked_number(2.5, 0.0, 10.0, integer=True)


def test_a_seed_is_a_whole_number_a_browser_holds_exactly():
    assert sl.checked_seed(5.0) == 5 and sl.checked_seed(sl.SEED_MAX) == sl.SEED_MAX
    for bad in (-1, 1e30, sl.SEED_MAX + 1, 0.5, math.nan, "7"):
        with pytest.raises(ValueError, match="seed"):
            sl.checked_seed(bad)
    with pytest.raises(ValueError, match="-1 is outside"):  # a whole-number range has no slack
        sl.checked_seed(-1)


def test_choices_checkboxes_and_ranges():
    assert sl.checked_choice("b", ("a", "b")) == "b"
    for bad in ("c", 5, None, ["a"]):
        with pytest.raises(ValueError, match="not one of the choices"):
            sl.checked_choice(bad, ("a", "b"))
    assert sl.checked_bool(np.bool_(True)) is True
    with pytest.raises(ValueError):
        sl.checked_bool(1)
    assert sl.checked_range([0.1, 0.2], 0.0, 1.0) == (0.1, 0.2)
    for bad in ((0.3, 0.2), (0.1,), (0.1, 0.2, 0.3), (0.1, math.nan), (0.1, 2.0), "ab"):
        with pytest.raises(ValueError):
            sl.checked_range(bad, 0.0, 1.0)


def test_a_pose_is_finite_near_the_domain_and_a_real_rotation():
    lower, upper = (0.0, -0.1), (0.4, 0.1)
    p, q = sl.checked_pose([0.2, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0], lower, upper)
    np.testing.assert_array_equal(p, (0.2, 0.0, 0.0))
    np.testing.assert_array_equal(q, (1.0, 0.0, 0.0, 0.0))  # made a unit quaternion
    for position, wxyz in [([0.2, 0, 0], [0, 0, 0, 0]), ([math.nan, 0, 0], [1, 0, 0, 0]),
                           ([0.2, 0, 0], [math.inf, 0, 0, 0]), ([1e300, 0, 0], [1, 0, 0, 0]),
                           ([0.2, 0, 0], [1e308, 1e308, 0, 0]), ([0.2, 0], [1, 0, 0, 0]),
                           ("abc", [1, 0, 0, 0]), (None, None), ([[0.2], [0], [0]], [1, 0, 0, 0])]:
        with pytest.raises(ValueError):
            sl.checked_pose(position, wxyz, lower, upper)


def test_a_setting_is_a_bool_a_short_text_a_finite_number_or_a_short_vector():
    assert sl.checked_setting(3) == 3 and isinstance(sl.checked_setting(3), int)
    assert sl.checked_setting((0.0, -9.81)) == [0.0, -9.81] and sl.checked_setting("pbf") == "pbf"
    for bad in (math.nan, 1e300, 10**30, [1.0] * 5, [], [math.inf, 0.0], "x" * 101, None, {"a": 1}):
        with pytest.raises(ValueError):
            sl.checked_setting(bad)


def test_what_a_message_shows_of_a_value_is_short():
    assert sl.brief("x" * 1000).endswith("…") and len(sl.brief("x" * 1000)) == 40
    assert sl.brief(10**5000) == "a number too long to show"


# -- the sliders follow the water's method (flowsim_core.models: each method's own) -------------

PAPER_KEYS = {"water.alpha", "water.beta", "water.gamma"}  # read by the paper's rules (a) and (c) only


def _built_since(gui, start: int) -> dict:
    """label -> handle of the sliders the panel made since `start` handles (its latest build)."""
    return {h.label: h for h in gui.handles[start:] if h.kind == "slider"}


def test_a_pbf_scene_s_panel_shows_pbf_s_sliders_and_each_moves_its_setting():
    from tests.test_presenter_sweep import presenter, run

    loop, gui, notes = presenter("dam-break-2d", "draft")  # the draft level runs water.method = "pbf"
    scene = loop.running.session.sim.scene
    assert scene.water.method == "pbf"
    shown = _built_since(gui, 0)
    assert not any(label[0] in "αβγ" for label in shown), sorted(shown)
    assert not {s.key for s in sl.sliders_for(scene)} & PAPER_KEYS
    h = scene.water.spacing
    # label -> (what the browser sends, the key, the value it must take: h_k/h is in spacings)
    moves = {
        "K iterations (per step)": (5.0, "water.pbf_iterations", 5),
        "XSPH c (per clock)": (0.1, "water.pbf_xsph", 0.1),
        "ε relaxation (× D_rest)": (0.02, "water.pbf_relaxation", 0.02),
        "h_k/h kernel support (× spacing)": (2.5, "water.radius", 2.5 * h),
    }
    assert shown["h_k/h kernel support (× spacing)"].value == pytest.approx(scene.water.radius / h, rel=1e-12)
    for label, (sent, key, taken) in moves.items():
        shown[label].fire(sent)
        run(loop, notes, 2)
        # rel 1e-12: h_k/h times h rounds by an ulp or so; the others are taken exactly
        assert lookup_param(loop.running.session.sim.scene, key) == pytest.approx(taken, rel=1e-12), label
    assert loop.running.session.sim.step_count == 8 and not notes.titled("Step rolled back"), notes.sent
    assert not notes.titled("Setting refused") and not notes.titled("Refused"), notes.sent


def test_switching_the_method_rebuilds_the_panel_with_the_method_s_sliders():
    from tests.test_presenter_sweep import presenter, run

    loop, gui, notes = presenter("dam-break-2d", "balanced")  # the paper's method
    assert {"α pressure (m³/s²)", "β viscosity (per clock)", "γ weight decay (1)"} <= set(_built_since(gui, 0))
    for method, present, absent in (("pbf", "K iterations (per step)", "α pressure (m³/s²)"),
                                    ("paper", "α pressure (m³/s²)", "K iterations (per step)")):
        start = len(gui.handles)
        gui.latest("Water method").fire(method)
        run(loop, notes, 2)
        assert loop.running.session.sim.scene.water.method == method
        shown = _built_since(gui, start)
        assert present in shown and absent not in shown, sorted(shown)
        assert "|g| gravity (m/s²)" in shown and "dt time step (s)" in shown  # both methods'
    assert not notes.titled("Step rolled back"), notes.sent


# -- a 3D scene's eddy field, vortex rings (slider_specs.ring_sliders) ---------------------------

RING_KEYS = [("smoke.eddies.wind", "magnitude"), ("smoke.eddies.wind", "azimuth"), ("smoke.eddies.wind", "elevation"),
             ("smoke.eddies.spawn_rate", ""), ("smoke.eddies.radius_min", "range"),
             ("smoke.eddies.circulation_min", "range"), ("smoke.eddies.decay", "")]


def wind_of(m: float, azimuth: float, elevation: float) -> tuple[float, float, float]:
    """The wind from its speed and angles in degrees, as the brief defines them: azimuth from +x
    toward +z about the vertical y, elevation above the x-z plane."""
    a, e = math.radians(azimuth), math.radians(elevation)
    return m * math.cos(e) * math.cos(a), m * math.sin(e), m * math.cos(e) * math.sin(a)


def test_a_3d_smoke_scene_gets_the_rings_sliders_with_its_file_s_values():
    scene = load_scene("chimney-3d")
    specs = sl.sliders_for(scene)
    assert [(s.key, s.part) for s in specs][:7] == RING_KEYS
    value = {(s.key, s.part): sl.slider_value(s, scene) for s in specs}
    # chimney-3d.toml's own values, as its file gives them: wind [0.5, 0, 0], the births' ranges
    rings = scene.raw["smoke"]["eddies"]
    assert rings["wind"] == [0.5, 0.0, 0.0] and value[("smoke.eddies.wind", "magnitude")] == 0.5
    assert value[("smoke.eddies.wind", "azimuth")] == 0.0 and value[("smoke.eddies.wind", "elevation")] == 0.0
    assert value[("smoke.eddies.radius_min", "range")] == (rings["radius_min"], rings["radius_max"])
    assert value[("smoke.eddies.circulation_min", "range")] == (rings["circulation_min"], rings["circulation_max"])
    flame = sl.sliders_for(load_scene("flame-3d"))  # the fire's rings and the smoke's, each named
    assert {s.label for s in flame} >= {"fire wind azimuth (° from +x)", "smoke wind elevation (°)",
                                        "fire ring circulation range (m²/s)", "smoke ring circulation range (m²/s)"}


@pytest.mark.parametrize("v, azimuth, elevation", [
    ((2.0, 0.0, 0.0), 0.0, 0.0), ((0.0, 0.0, 2.0), 90.0, 0.0), ((-1.0, 0.0, 0.0), 180.0, 0.0),
    ((0.0, 0.0, -3.0), -90.0, 0.0), ((1.0, 1.0, 0.0), 0.0, 45.0), ((1.0, -math.sqrt(2.0), 1.0), 45.0, -45.0),
    ((0.0, 0.15, 0.0), None, 90.0), ((0.0, -3.0, 0.0), None, -90.0), ((0.0, 0.0, 0.0), None, None),
])
def test_a_wind_s_azimuth_and_elevation_and_the_vector_back_from_them(v, azimuth, elevation):
    # the angles worked by hand; None: the vector has none (a vertical one no azimuth, zero neither)
    for part, want in (("azimuth", azimuth), ("elevation", elevation)):
        got = sl.vector_angle(part, v)
        assert got == pytest.approx(want, abs=1e-12) if want is not None else got is None, (part, v, got)
    m = float(np.linalg.norm(v))
    back = sl.compose_angles(m, azimuth or 0.0, elevation or 0.0)
    # 1e-12: cos and sin of the angles round each component by a few ulps
    np.testing.assert_allclose(back, v, atol=1e-12)
    np.testing.assert_allclose(back, wind_of(m, azimuth or 0.0, elevation or 0.0), atol=1e-15)


def test_a_range_slider_on_x_min_is_the_pair_x_min_x_max_sent_as_x_range():
    assert sl.range_keys("smoke.eddies.circulation_min") == (
        "smoke.eddies.circulation_min", "smoke.eddies.circulation_max", "smoke.eddies.circulation_range")
    assert sl.range_keys("fire.eddies.radius_min")[2] == "fire.eddies.radius_range"


# -- moved through the loop: each slider changes exactly the parameter it names ------------------


def flat(tables, path: str = "") -> dict:
    """path -> value of every checked parameter (tests.test_presenter_sweep.checked's tables)."""
    if isinstance(tables, dict):
        return {k: v for name, sub in tables.items() for k, v in flat(sub, f"{path}.{name}".lstrip(".")).items()}
    return {path: tables}


def test_each_ring_slider_of_chimney_3d_moves_exactly_the_parameter_it_names():
    from tests.test_presenter_sweep import checked, presenter, run

    loop, gui, notes = presenter("chimney-3d", "balanced")
    labels = {(s.key, s.part): s.label for s in sl.sliders_for(loop.running.session.sim.scene)}
    handle = {kp: gui.latest(label) for kp, label in labels.items()}
    speed, azimuth, elevation = (handle[("smoke.eddies.wind", p)] for p in ("magnitude", "azimuth", "elevation"))
    # (slider, what the browser sends, {parameter: the value it must take}); a wind move keeps
    # the other two sliders' values: the speed 0.5 m/s of the file, then each angle as last set
    rings = loop.running.session.sim.scene.raw["smoke"]["eddies"]  # ranges inside the file's, both ends moved
    radius = (rings["radius_min"] + 0.05, rings["radius_max"] - 0.05)
    circulation = (round(1.2 * rings["circulation_min"], 6), round(0.9 * rings["circulation_max"], 6))
    moves = [
        (azimuth, 30.0, {"smoke.eddies.wind": wind_of(0.5, 30.0, 0.0)}),
        (elevation, -20.0, {"smoke.eddies.wind": wind_of(0.5, 30.0, -20.0)}),
        (speed, 0.8, {"smoke.eddies.wind": wind_of(0.8, 30.0, -20.0)}),
        (azimuth, -135.0, {"smoke.eddies.wind": wind_of(0.8, -135.0, -20.0)}),
        (handle[("smoke.eddies.spawn_rate", "")], 0.5, {"smoke.eddies.spawn_rate": 0.5}),
        (handle[("smoke.eddies.decay", "")], 0.95, {"smoke.eddies.decay": 0.95}),
        (handle[("smoke.eddies.radius_min", "range")], radius,
         {"smoke.eddies.radius_min": radius[0], "smoke.eddies.radius_max": radius[1]}),
        (handle[("smoke.eddies.circulation_min", "range")], circulation,
         {"smoke.eddies.circulation_min": circulation[0], "smoke.eddies.circulation_max": circulation[1]}),
    ]
    for h, sent, taken in moves:
        before = flat(checked(loop.running.session.sim.scene))
        h.fire(sent)
        run(loop, notes, 1)
        after = flat(checked(loop.running.session.sim.scene))
        changed = {k for k in after if after[k] != before[k]}
        assert changed == set(taken), (h.label, changed)
        for key, want in taken.items():
            # 1e-12: the angles' cos and sin, and the slider's own round trip, round by a few ulps
            np.testing.assert_allclose(after[key], want, rtol=1e-12, atol=1e-12, err_msg=h.label)
    assert not notes.titled("Setting refused") and not notes.titled("Refused"), notes.sent
    assert loop.running.session.sim.step_count == len(moves) and not notes.titled("Step rolled back"), notes.sent


def test_a_circulation_range_moved_past_either_end_is_applied_in_the_order_that_keeps_it_ordered():
    from tests.test_presenter_sweep import presenter, run

    loop, gui, notes = presenter("chimney-3d", "balanced")
    rng = gui.latest("ring circulation range (m²/s)")
    for sent in ((0.12, 0.16), (0.01, 0.02), (0.005, 0.17)):  # wholly above the range in force, below, round it
        rng.fire(sent)
        run(loop, notes, 1)
        e = loop.running.session.sim.scene.models_params["smoke"].eddies
        assert (e.circulation_min, e.circulation_max) == sent
    assert not notes.titled("Setting refused"), notes.sent
