"""Scenes as data: every file loads and checks; obstacles hold in the 3D stream."""

import re

import numpy as np
import pytest

from flowsim_core.params import ParamError
from flowsim_core.scenes import QUALITY_LEVELS, load_scene, parse_value, scene_dir, scene_names
from flowsim_core.simulation import Simulation


@pytest.mark.parametrize("name", scene_names())
def test_every_scene_file_names_its_units(name):
    # every numeric parameter line of a scene carries its unit (or "1" / a ratio) in a comment
    text = (scene_dir() / f"{name}.toml").read_text()
    scene = load_scene(name)
    assert scene.name == name
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if key in {"spacing", "radius", "alpha", "dt", "lower", "upper", "velocity", "gravity"}:
            assert "#" in line, f"{name}: {line!r} has no unit comment"


def test_parse_value_reads_toml_literals():
    assert parse_value("1.5") == 1.5
    assert parse_value("[0, -9.81]") == [0, -9.81]
    assert parse_value("true") is True
    assert parse_value("meshes/rock.obj") == "meshes/rock.obj"


def test_override_of_array_item_and_bad_index():
    scene = load_scene("stream-3d", ["obstacle.1.scale=0.1"])
    assert scene.obstacles[1].scale == 0.1
    with pytest.raises(ParamError, match="has no item 7"):
        load_scene("stream-3d", ["obstacle.7.scale=0.1"])


def test_stream_3d_never_leaves_a_particle_inside_a_rock():
    sim = Simulation(load_scene("stream-3d", ["water.block.0.upper=[0.9, 0.12, 0.3]"]))
    assert len(sim.obstacles) == 3
    hits_before = sim.water.collisions
    for step in range(120):
        sim.step()
        if step % 10 == 9:
            # the exact winding-number test against the rocks' triangles, not the distance grid
            assert not sim.obstacles.exact_inside(sim.water.positions).any()
    assert sim.water.collisions > hits_before  # the water did meet the rocks
    assert np.all(np.isfinite(sim.water.velocities))


@pytest.mark.parametrize("name, override, where", [
    ("dam-break-2d", "domain.upper=[-1.0, 1.0]", "domain"),
    ("dam-break-2d", "water.block.0.upper=[0.0, 0.1]", "water.block[0]"),
    ("chimney", "smoke.source.0.upper=[0.0, 0.0]", "smoke.source[0]"),
    ("chimney", "smoke.eddies.spawn.0.lower=[9.0, 0.0]", "smoke.eddies.spawn[0]"),
])
def test_every_box_is_checked_by_one_rule(name, override, where):
    # params.check_box: domain, water blocks, smoke sources and eddy spawn boxes alike
    with pytest.raises(ParamError, match=rf"^{re.escape(where)}: upper .* must exceed lower .* on every axis$"):
        load_scene(name, [override])


@pytest.mark.parametrize("override, message", [
    ("smoke.eddies=3", r"smoke.eddies: expected a table \(\[smoke.eddies\]\), got 3"),
    ("smoke.source=1", r"smoke.source: expected an array of tables \(\[\[smoke.source\]\]\), got 1"),
])
def test_nested_tables_must_be_tables(override, message):
    with pytest.raises(ParamError, match=message):
        load_scene("chimney", [override])


def test_an_obstacle_setting_takes_effect_at_the_next_reset():
    sim = Simulation(load_scene("channel-circle"))
    kept = sim.obstacles
    sim.reset()
    assert sim.obstacles is kept  # nothing changed: the set (and any live edits to it) is kept
    sim.set_param("obstacle.0.translate", [2.0, 0.1])
    sim.reset()
    np.testing.assert_allclose(sim.obstacles[0].matrix[:2, 3], [2.0, 0.1])
    fresh = Simulation(sim.scene)  # a reset is a new simulation of the scene as it is now
    np.testing.assert_array_equal(sim.obstacles[0].matrix, fresh.obstacles[0].matrix)
    np.testing.assert_array_equal(sim.water.positions, fresh.water.positions)
    # the water starts round the cylinder where it now stands, and meets it there
    assert sim.obstacles.signed_distance(sim.water.positions).min() > 0
    assert kept.signed_distance(sim.water.positions).min() < 0  # the old place is filled
    hits = 0
    for _ in range(20):
        sim.step()
        hits = sim.water.collisions
    assert hits > 0


QUALITY_SCENE = """
[scene]
name = "q"
dimension = 2
models = ["water"]
[domain]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
[water]
spacing = 0.05
radius = 0.1
alpha = 0.001
dt = 0.002
[quality]
draft = ["water.dt=0.004", "water.spacing=0.1", "water.radius=0.2"]
accurate = ["water.dt=0.001"]
"""


def test_a_quality_level_applies_its_overrides_and_the_callers_win(tmp_path):
    path = tmp_path / "q.toml"
    path.write_text(QUALITY_SCENE)
    assert load_scene(str(path)).water.dt == 0.002  # balanced: the scene as written
    draft = load_scene(str(path), quality="draft")
    assert (draft.water.dt, draft.water.spacing) == (0.004, 0.1)
    assert load_scene(str(path), ["water.dt=0.003"], quality="draft").water.dt == 0.003
    assert load_scene(str(path), quality="accurate").water.dt == 0.001
    with pytest.raises(ParamError, match="quality: unknown level 'fast'"):
        load_scene(str(path), quality="fast")


@pytest.mark.parametrize("table, message", [
    ('[quality]\nbalanced = ["water.dt=0.1"]', r"quality.balanced: unknown level"),
    ('[quality]\ndraft = "water.dt=0.1"', r"quality.draft: expected a list"),
    ('[quality]\ndraft = ["water.nothing=1"]', r"water.nothing: unknown parameter"),
])
def test_a_bad_quality_table_is_refused_in_one_line(tmp_path, table, message):
    path = tmp_path / "q.toml"
    path.write_text(QUALITY_SCENE.split("[quality]")[0] + table)
    with pytest.raises(ParamError, match=message):
        load_scene(str(path), quality="draft")


@pytest.mark.parametrize("name", scene_names())
def test_every_shipped_scene_loads_at_every_quality(name):
    for level in QUALITY_LEVELS:
        load_scene(name, quality=level)
