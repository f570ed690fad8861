"""The parameter sliders (app/viewer/sliders.py): which a scene gets, their ranges, and the vector
parameters composed from a magnitude and a direction."""

import numpy as np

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
