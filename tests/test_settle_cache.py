"""The cache of settled water (flowsim_core/settle_cache.py): a second load of a scene that settles
reads the state the first one settled, steps to the same bytes as a fresh settle, and a file that
is not that state, or a folder that cannot be written, only costs a fresh settle."""

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from flowsim_app.cli import main
from flowsim_app.viewer import Viewer
from flowsim_core import Simulation, load_scene, settle_cache
from flowsim_core import water as water_module
from flowsim_core.settle_cache import cache_dir, read_state, settle_key, write_state
from tests.browser import wait_until

# dam-break-2d coarsened: 800 particles (h = 5 mm, R = 2.5 h) settled for 80 steps behind the gate
COARSE = ("water.spacing=0.005", "water.radius=0.0125", "water.settle_time=0.01")
COMPARED = ("positions", "velocities", "ids", "fill", "emit_phase")


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("FLOWSIM_CACHE_DIR", str(folder))
    return folder


@pytest.fixture
def settle_steps(monkeypatch) -> list:
    """Counts the settle's steps: settle_water steps through the water module's step_water."""
    calls = []
    real = water_module.step_water

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(water_module, "step_water", counted)
    return calls


def build(overrides=COARSE, name="dam-break-2d", **kw) -> Simulation:
    return Simulation(load_scene(name, list(overrides)), **kw)


def stepped(sim: Simulation, steps: int = 5) -> dict:
    for _ in range(steps):
        sim.step()
    return {name: getattr(sim.water, name).copy() for name in COMPARED}


def assert_same_bytes(a: dict, b: dict) -> None:
    for name in COMPARED:  # exact: the cache must give the run a fresh settle gives, bit for bit
        assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
        assert a[name].tobytes() == b[name].tobytes(), name


def cache_files(folder: Path) -> list[Path]:
    return sorted(folder.glob("settled-water-*.npz"))


def test_the_second_build_reads_the_settle_and_steps_to_the_same_bytes(cache, settle_steps):
    fresh = build()
    assert len(settle_steps) == 80  # settle_time / dt = 0.01 / 1.25e-4: the first build settles
    assert len(cache_files(cache)) == 1
    settle_steps.clear()
    cached = build(seed=12345)  # the seed does not enter the key: neither the lattice nor the settle draws
    assert settle_steps == []  # the second build settles nothing
    for name in ("next_id", "time", "emitted", "removed", "collisions", "budget_hits", "image_skin"):
        assert getattr(cached.water, name) == getattr(fresh.water, name), name
    assert_same_bytes(stepped(fresh), stepped(cached))


def test_a_reset_reads_the_cache_too(cache, settle_steps):
    sim = build()
    reference = stepped(sim)
    settle_steps.clear()
    sim.reset()
    assert settle_steps == []
    assert_same_bytes(reference, stepped(sim))


def test_the_progress_callback_is_called_while_settling_and_not_on_a_hit(cache):
    seen = []
    build(progress=seen.append)
    # 0 first, then increasing fractions (at most one per SETTLE_PROGRESS_EVERY), 1.0 at the end
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    assert all(0.0 <= f <= 1.0 for f in seen)
    again = []
    build(progress=again.append)
    assert again == []


def test_progress_is_rate_limited(monkeypatch):
    reads = []  # a clock that is 10 ms later at every read

    def clock():
        reads.append(1)
        return 0.01 * len(reads)

    monkeypatch.setattr(water_module.time, "monotonic", clock)
    monkeypatch.setattr(water_module, "step_water", lambda *args, **kwargs: None)  # the calls, not the water
    params = load_scene("dam-break-2d", list(COARSE[:2]) + ["water.settle_time=0.2"]).water  # 1600 steps
    seen = []
    water_module.settle_water(water_module.init_water(params), params, load_scene("dam-break-2d").domain,
                              progress=seen.append)
    elapsed = 0.01 * len(reads)  # s on that clock: 1600 reads and more
    assert elapsed >= 16.0 and seen[-1] == 1.0
    # at most one call per SETTLE_PROGRESS_EVERY = 0.1 s of it (the first at once), besides the final 1.0;
    # and not far fewer: it reports as it goes
    assert 0.5 * elapsed / water_module.SETTLE_PROGRESS_EVERY <= len(seen) - 1 <= elapsed / 0.1 + 1


CORRUPTIONS = {
    "not an npz": lambda path, key, state: path.write_bytes(b"flowsim? no: a text file\n" * 40),
    "empty": lambda path, key, state: path.write_bytes(b""),
    "truncated": lambda path, key, state: path.write_bytes(path.read_bytes()[: path.stat().st_size // 2]),
    "another key inside": lambda path, key, state: write_state(path, "0" * 64, state, 0),
    "another format": lambda path, key, state: np.savez(path, meta=np.array(json.dumps({"format": "x/9", "key": key})),
                                                        **{n: getattr(state, n) for n in COMPARED}),
    "float32 positions": lambda path, key, state: write_state(
        path, key, _with(state, positions=state.positions.astype(np.float32)), 0),
    "a missing array": lambda path, key, state: _drop_array(path, "fill"),
    "wrong shape": lambda path, key, state: write_state(path, key, _with(state, velocities=state.velocities[:-1]), 0),
    "non-finite": lambda path, key, state: write_state(path, key, _with(state, positions=state.positions * np.nan), 0),
}


def _with(state, **arrays):
    out = state.copy()
    for name, a in arrays.items():
        setattr(out, name, a)
    return out


def _drop_array(path: Path, name: str) -> None:
    with np.load(path) as z:
        kept = {k: z[k] for k in z.files if k != name}
    np.savez(path, **kept)


@pytest.mark.parametrize("kind", list(CORRUPTIONS))
def test_a_broken_or_foreign_file_is_ignored_and_rebuilt(kind, cache, settle_steps):
    reference = build()
    [path] = cache_files(cache)
    scene = load_scene("dam-break-2d", list(COARSE))
    key = settle_key(scene.water, scene.domain, reference.obstacles)
    assert path.name == f"settled-water-{key}.npz"
    with np.errstate(invalid="ignore"):  # the "non-finite" corruption makes NaNs on purpose
        CORRUPTIONS[kind](path, key, reference.water)
    assert read_state(path, key, scene.water) is None  # the file reads as no state
    settle_steps.clear()
    rebuilt = build()  # no error: a fresh settle
    assert len(settle_steps) == 80
    assert read_state(path, key, scene.water) is not None  # and the file is whole again
    settle_steps.clear()
    again = build()
    assert settle_steps == []
    ran = stepped(reference)
    assert_same_bytes(ran, stepped(rebuilt))
    assert_same_bytes(ran, stepped(again))


@pytest.mark.parametrize("change", ["water.alpha=0.125", "water.settle_upper=[0.1, 0.3]", "domain.upper=[0.8, 0.5]",
                                    "water.method=pbf"])
def test_a_changed_parameter_misses_the_cache(change, cache, settle_steps):
    build()
    settle_steps.clear()
    build(overrides=(*COARSE, change))
    assert len(settle_steps) == 80
    assert len(cache_files(cache)) == 2


def test_a_moved_obstacle_misses_the_cache(cache, settle_steps):
    overrides = ["water.settle_time=0.002"]  # channel-circle, settled for a few steps round its cylinder
    sim = build(overrides, name="channel-circle")
    steps = len(settle_steps)
    assert steps > 0
    settle_steps.clear()
    sim.reset()
    assert settle_steps == []  # the same obstacle where it was: a hit
    sim.obstacles[0].set_pose(translate=(1.1, 0.05))  # a live move, kept by reset
    sim.reset()
    assert len(settle_steps) == steps
    scene = sim.scene
    keys = {settle_key(scene.water, scene.domain, sim.obstacles)}
    sim.obstacles[0].set_pose(scale=1.2)
    keys.add(settle_key(scene.water, scene.domain, sim.obstacles))
    assert len(keys) == 2 and len(cache_files(cache)) == 2


def test_the_code_enters_the_key(cache, monkeypatch):
    scene = load_scene("dam-break-2d", list(COARSE))
    before = settle_key(scene.water, scene.domain)
    monkeypatch.setattr(settle_cache, "code_digest", lambda: "another version of the kernels")
    assert settle_key(scene.water, scene.domain) != before
    sources = {p.name for p in settle_cache.settle_sources()}
    # the modules the settle runs through, found from water.py's imports and the obstacles package
    assert {"water.py", "water_kernels.py", "pbf.py", "pbf_kernels.py", "boundaries.py", "neighbours.py",
            "particles.py", "domain.py", "jit.py", "field.py", "obstacle.py", "settle_cache.py"} <= sources
    assert not {"smoke.py", "fire.py", "simulation.py", "scenes.py"} & sources  # what the settle never runs


def test_without_its_sources_the_code_is_not_keyed_and_nothing_is_kept(cache, monkeypatch, settle_steps):
    monkeypatch.setattr(settle_cache, "code_digest", lambda: "")  # as code_digest answers then
    build()
    build()
    assert len(settle_steps) == 160 and not cache.exists()


def test_an_unwritable_folder_still_runs(tmp_path, monkeypatch, settle_steps):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("FLOWSIM_CACHE_DIR", str(blocker / "cache"))  # no folder can be made under a file
    assert cache_dir() == blocker / "cache"
    first = build()
    second = build()
    assert len(settle_steps) == 160  # both settled: nothing could be kept
    assert list(tmp_path.iterdir()) == [blocker]  # and no temporary file was left anywhere
    assert_same_bytes(stepped(first), stepped(second))


def test_the_folder_is_chosen_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FLOWSIM_CACHE_DIR", str(tmp_path / "own"))
    assert cache_dir() == tmp_path / "own"
    monkeypatch.delenv("FLOWSIM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "flowsim"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "flowsim"


def test_the_tests_never_use_the_home_cache():
    assert not cache_dir().resolve().is_relative_to((Path.home() / ".cache").resolve())


def test_flowsim_run_uses_the_cache(cache, tmp_path, settle_steps):
    args = ["run", "dam-break-2d", *(a for o in COARSE for a in ("--set", o)), "--steps", "2", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a.npz")]) == 0
    assert len(cache_files(cache)) == 1 and len(settle_steps) == 80  # the run's own steps are not counted
    settle_steps.clear()
    assert main([*args, "--out", str(tmp_path / "b.npz")]) == 0
    assert settle_steps == []  # no settle the second time
    with np.load(tmp_path / "a.npz") as a, np.load(tmp_path / "b.npz") as b:
        for name in a.files:
            assert a[name].tobytes() == b[name].tobytes(), name


SETTLING = """
[scene]
name = "settling"
dimension = 2
models = ["water"]

[domain]
lower = [0.0, 0.0]
upper = [0.4, 0.2]

[water]
spacing = 0.01
radius = 0.025
alpha = 0.02
dt = 0.001
settle_time = 0.05
settle_upper = [0.1, 0.2]
gravity = [0.0, -9.81]

[[water.block]]
lower = [0.0, 0.0]
upper = [0.1, 0.1]
"""


def test_the_live_panel_shows_the_settle_while_a_scene_is_built(tmp_path, cache, monkeypatch):
    path, other = tmp_path / "settling.toml", tmp_path / "other.toml"
    path.write_text(SETTLING)
    other.write_text(SETTLING.replace("settle_time = 0.05", "settle_time = 0.06"))  # another key: a settle
    # each settle says 40 %, then waits until the test has seen it in the panel, then settles as ever
    release, real = threading.Event(), water_module.settle_water

    def held(state, params, domain, obstacles=None, progress=None):
        progress(0.4)
        release.wait(30)
        return real(state, params, domain, obstacles, progress=progress)

    monkeypatch.setattr(water_module, "settle_water", held)
    viewer = Viewer(str(path), port=0, log=lambda m: None, out_dir=tmp_path)
    viewer.start()
    try:
        def text():
            return viewer.nodes.panel.stats.content  # what every browser is sent

        # the first scene: no frame shown yet, so the building thread writes the note itself
        wait_until(lambda: "settling the water: 40 %" in text(), what="the first settle's note")
        release.set()
        viewer.wait_ready(60)
        wait_until(lambda: "settling the water" not in text(), what="the note gone")
        release.clear()
        gen = viewer.info.gen
        viewer.requests.switch(str(other))
        # a switch: the note beside the numbers of the scene that runs on meanwhile
        wait_until(lambda: "settling the water: 40 %" in text(), what="the switch's settle note")
        assert "<b>settling</b> · running" in text()
        release.set()
        wait_until(lambda: viewer.info.gen != gen, what="the new scene")
        wait_until(lambda: "settling the water" not in text(), what="the note gone")
    finally:
        release.set()
        viewer.stop()
