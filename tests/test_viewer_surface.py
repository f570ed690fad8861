"""3D water's surface (app/viewer/surface.py): the mesh of the particles, where none can be built
the points, the governor of its rate and resolution on a fake clock, and the viewer showing it
(in a browser too, where one is installed)."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
import trimesh
import viser
from websockets.sync.client import connect

from flowsim_app.viewer import Viewer
from flowsim_app.viewer import surface as sf
from tests.browser import chromium, missing_browser, wait_for_clients, wait_until

H = 0.02  # m, the lattice spacing of the test blocks


def lattice(n: int, spacing: float = H, origin=(0.3, -0.1, 0.05)) -> np.ndarray:
    """An n × n × n block of particles at the centres of its lattice's cells: the block spans
    [origin, origin + n h] on each axis."""
    idx = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return ((idx + 0.5) * spacing + np.asarray(origin)).astype(np.float32)


# ------------------------------------------------------------------------------------------------
# no surface: the points show


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 5])
def test_no_surface_from_a_handful_of_particles(n):
    pts = lattice(2)[:n]  # neighbours on the lattice, as close as water's particles are
    assert sf.reconstruct(pts, H) is None
    built = sf.build(pts, H, sf.CUBE_SIZES[0])
    assert built.mesh is None and built.error is None and built.nbytes == 0


def test_no_surface_from_an_empty_or_broken_frame():
    assert sf.reconstruct(np.zeros((0, 3), np.float32), H) is None
    nan = lattice(3)
    nan[:] = np.nan  # rows that are not finite are left out: none is left
    assert sf.reconstruct(nan, H) is None


def test_spray_alone_is_no_surface_but_spray_beside_a_body_is_drawn():
    rng = np.random.default_rng(3)
    spray = rng.uniform(0.0, 1.0, (300, 3)).astype(np.float32)  # 300 drops in 1 m^3: ~10 h apart
    assert sf.reconstruct(spray, H) is None
    block = lattice(6)
    mesh = sf.reconstruct(np.concatenate([block, spray + 2.0]), H)
    assert mesh is not None
    v, _ = mesh
    assert v.max() > 2.0  # the drops are drawn too, beside the block
    assert sf.reconstruct(block, H) is not None


def test_pysplashsurf_raising_is_no_surface_and_said_once(monkeypatch):
    import pysplashsurf

    def broken(*args, **kwargs):
        raise RuntimeError("cannot reconstruct")

    monkeypatch.setattr(pysplashsurf, "reconstruct_surface", broken)
    built = sf.build(lattice(6), H, 1.5)
    assert built.mesh is None and built.error == "RuntimeError: cannot reconstruct"
    said = []
    worker = sf.SurfaceWorker(build=sf.build, log=said.append)
    for step in (1, 2):
        s = worker.step(((1, 0, step), lattice(6), H))
        assert s.mesh is None and s.step == step
    assert len(said) == 1 and "the points show instead: RuntimeError: cannot reconstruct" in said[0]


# ------------------------------------------------------------------------------------------------
# a block of water reads as the block


@pytest.mark.parametrize("cube", sf.CUBE_SIZES)
def test_a_block_on_its_lattice_gives_a_closed_mesh_of_its_volume(cube):
    n = 16
    lo = np.array([0.3, -0.1, 0.05])
    hi = lo + n * H
    v, f = sf.reconstruct(lattice(n), H, cube)
    assert v.dtype == np.float32 and f.dtype == np.uint32
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert len(mesh.split(only_watertight=False)) == 1
    # Each particle's share of the block is a cube of side h, so the block ends half a spacing past
    # its outer particles: the colour field's iso-surface sits there, moved by marching cubes'
    # linear interpolation on its grid (up to 1.5 h) by a fraction of a cell: within h/4.
    assert np.all(np.abs(v.min(axis=0) - lo) <= 0.25 * H), (v.min(axis=0) - lo) / H
    assert np.all(np.abs(v.max(axis=0) - hi) <= 0.25 * H), (v.max(axis=0) - hi) / H
    # A box whose faces each move by at most d changes its volume by at most about 6 d / L; its
    # edges and corners, rounded over the kernel's reach (h), take off about 1 % more at n = 16.
    # The volume is positive: the faces point outwards.
    assert mesh.volume == pytest.approx((n * H) ** 3, rel=6 * 0.25 / n)


def test_the_child_process_builds_what_this_process_builds():
    child = sf.ChildBuilder()
    try:
        pts = lattice(10)
        there, here = child(pts, H, 2.0), sf.build(pts, H, 2.0)
        assert there.error is None and 0 < there.cpu <= there.seconds + 1e-3  # one thread: compute within wall time
        assert np.array_equal(there.mesh[0], here.mesh[0]) and np.array_equal(there.mesh[1], here.mesh[1])
        assert there.nbytes == 12 * (len(here.mesh[0]) + len(here.mesh[1]))
        none = child(lattice(2)[:3], H, 2.0)  # and the same process answers the next one
        assert none.mesh is None and none.error is None
    finally:
        child.close()
    assert not child.started


# ------------------------------------------------------------------------------------------------
# the governor, on a fake clock


def drive(cost, nbytes, clients=1, seconds=30.0, count=lambda t: 10_000, governor=None, waits=1.0,
          behind=lambda t: False):
    """Run a SurfaceWorker on a fake clock for `seconds`: each surface takes `cost(cube, count)`
    seconds of compute, `waits` times that of the clock (more than 1: it waited for a core), and
    makes `nbytes(cube)` bytes; `behind(t)`: the simulation runs behind real time. Returns its
    governor and the surfaces' (start, cube, compute seconds, bytes)."""
    now = [0.0]
    log = []

    def fake_build(points, spacing, cube):
        t = cost(cube, len(points))
        start = now[0]
        now[0] += waits * t
        k = int(nbytes(cube)) // 24  # vertices (12 bytes) and faces (12 bytes) alike
        mesh = (np.zeros((k, 3), np.float32), np.zeros((k, 3), np.uint32))
        log.append((start, cube, t, 24 * k))
        return sf.Built(mesh, waits * t, t)

    g = governor or sf.SurfaceGovernor()
    worker = sf.SurfaceWorker(build=fake_build, governor=g, clock=lambda: now[0], clients=lambda: clients)
    step = 0
    while now[0] < seconds:
        now[0] += g.wait(now[0], clients, behind(now[0]))
        step += 1
        worker.step(((1, 0, step), np.zeros((count(now[0]), 3), np.float32), H))
    return g, log


def window(log, t0, t1):
    return [e for e in log if t0 <= e[0] < t1]


QUARTER = 0.25  # the governor's rules, checked at a budget of a quarter of a core (the numbers below)


def quarter():
    return sf.SurfaceGovernor(budget=QUARTER)


def test_cheap_surfaces_come_at_the_most_rate():
    g, log = drive(lambda cube, n: 0.005, lambda cube: 2e5)
    assert g.level == 0
    assert len(window(log, 10.0, 20.0)) == pytest.approx(10 * sf.MAX_RATE, abs=1)  # 20 a second


def test_behind_real_time_the_surfaces_go_at_the_least_rate_then_back_up():
    # 5 ms of compute: the budget would allow 100 a second, MAX_RATE holds it at 20
    g, log = drive(lambda cube, n: 0.005, lambda cube: 2e5, behind=lambda t: 10.0 <= t < 20.0)
    assert len(window(log, 11.0, 19.0)) == pytest.approx(8 * sf.MIN_RATE, abs=1)  # 10 a second
    assert len(window(log, 21.0, 29.0)) == pytest.approx(8 * sf.MAX_RATE, abs=1)  # 20 again
    assert g.level == 0  # the rate went down, not the resolution


def test_short_of_cpu_the_rate_goes_down_then_the_resolution():
    # the work scales with the grid's cells at the surface: 40 ms at 1.5 radii, 22.5 ms at 2.0
    g, log = drive(lambda cube, n: 0.040 * (1.5 / cube) ** 2, lambda cube: 2e5, governor=quarter())
    assert g.cube == 2.0  # 1.5 allowed 0.25 / 0.040 = 6.25 a second, below MIN_RATE
    late = window(log, 20.0, 30.0)
    rate = len(late) / 10.0
    assert rate == pytest.approx(QUARTER / 0.0225, rel=0.02)  # 11.1 a second: the budget's
    assert rate >= sf.MIN_RATE
    assert sum(e[2] for e in late) / 10.0 == pytest.approx(QUARTER, rel=0.02)  # a quarter of a core
    # the first second, before any change of resolution: the budget's rate at the finest grid
    assert len(window(log, 0.0, 1.0)) == pytest.approx(QUARTER / 0.040, abs=1)
    assert all(e[1] == 1.5 for e in window(log, 0.0, sf.HOLD - 0.1))


def test_work_that_coarsening_cannot_cut_gets_the_budget_only():
    g, log = drive(lambda cube, n: 0.060, lambda cube: 2e5, governor=quarter())  # all per particle
    assert g.cube == sf.CUBE_SIZES[-1]
    changes = [b[0] for a, b in zip(log, log[1:]) if a[1] != b[1]]
    assert len(changes) == len(sf.CUBE_SIZES) - 1
    assert all(t1 - t0 >= sf.HOLD for t0, t1 in zip(changes, changes[1:]))
    for t in range(5, 30, 5):  # every 5 s window holds the budget: the simulation keeps its cores
        assert sum(e[2] for e in window(log, t, t + 5)) / 5.0 <= QUARTER + 0.060 / 5.0


def test_kept_waiting_for_a_core_the_resolution_goes_down():
    # 20 ms of compute at 1.5 radii (the budget would allow 12.5 a second), but six times that of
    # wall time, the child waiting behind the simulation for a core: 8.3 a second at most
    g, log = drive(lambda cube, n: 0.020 * (1.5 / cube) ** 2, lambda cube: 2e5, waits=6.0, governor=quarter())
    assert g.cube == 2.0  # 11.25 ms of compute, 67.5 ms of wall time: 14.8 a second
    late = window(log, 20.0, 30.0)
    assert len(late) / 10.0 == pytest.approx(1 / (6 * 0.01125), rel=0.02)
    assert sum(e[2] for e in late) / 10.0 <= QUARTER  # 17 % of a core


@pytest.mark.parametrize("clients", [1, 4, 16, 30])
def test_the_bytes_sent_keep_under_the_cap_as_browsers_join(clients):
    area = lambda cube: 4e5 * (1.5 / cube) ** 2  # noqa: E731 - 0.4 MB a surface at the finest grid
    g, log = drive(lambda cube, n: 0.001, area, clients=clients)
    for t in range(5, 30, 5):
        sent = clients * sum(e[3] for e in window(log, t, t + 5))
        assert sent / 5.0 <= sf.BYTE_RATE + clients * 4e5 / 5.0  # within one surface of the cap
    # the finest grid whose rate under the cap is MIN_RATE at least (the coarsest if none is)
    rates = [min(sf.MAX_RATE, sf.BYTE_RATE / (clients * area(c))) for c in sf.CUBE_SIZES]
    level = next((i for i, r in enumerate(rates) if r >= sf.MIN_RATE), len(rates) - 1)
    assert level == {1: 0, 4: 0, 16: 2, 30: 3}[clients]  # by hand: 20, 20, 13.9 and 10.7 surfaces a second
    assert g.level == level
    assert len(window(log, 20.0, 30.0)) / 10.0 == pytest.approx(rates[level], rel=0.02)


def test_the_resolution_comes_back_when_the_water_shrinks():
    per_particle = lambda cube, n: 0.040 * (1.5 / cube) ** 2 * n / 10_000  # noqa: E731
    g, log = drive(per_particle, lambda cube: 2e5, count=lambda t: 10_000 if t < 10 else 2_000, governor=quarter())
    assert all(e[1] == 2.0 for e in window(log, 8.0, 10.0))  # coarse while the water was large
    assert g.level == 0 and all(e[1] == 1.5 for e in window(log, 15.0, 30.0))


# ------------------------------------------------------------------------------------------------
# the worker thread


def test_the_worker_builds_the_latest_frame_only_and_each_once():
    built = []
    ready = threading.Event()

    def record(points, spacing, cube):
        built.append(len(points))
        return sf.build(points, spacing, cube)

    worker = sf.SurfaceWorker(build=record, on_ready=ready.set)
    for step, n in enumerate((4, 5, 6), start=1):  # three frames before the thread runs: the last counts
        worker.submit(1, 0, step, lattice(n), H)
    stop = threading.Event()
    t = threading.Thread(target=worker.run, args=(stop,), daemon=True)
    t.start()
    try:
        assert ready.wait(30)
        s = worker.latest()
        assert (s.gen, s.serial, s.step) == (1, 0, 3) and s.mesh is not None and built == [6 ** 3]
        ready.clear()
        worker.submit(1, 0, 3, lattice(6), H)  # the same frame again (the stream re-shows it): not rebuilt
        assert not ready.wait(0.5) and built == [6 ** 3]
    finally:
        stop.set()
        worker.wake()
        t.join(10)
    assert not t.is_alive()


# ------------------------------------------------------------------------------------------------
# the viewer


TANK = """
[scene]
name = "tank-3d"
dimension = 3
models = ["water"]

[domain]
lower = [0.0, 0.0, 0.0]
upper = [0.2, 0.15, 0.05]

[water]
spacing = 0.005
radius = 0.00825
pressure = "density"
alpha = 0.2
beta = 0.1
gamma = 4.6
gravity = [0.0, -9.81, 0.0]
dt = 0.00025
budget = 2000

[[water.block]]
lower = [0.0, 0.0, 0.0]
upper = [0.05, 0.1, 0.05]
"""


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    path = tmp_path_factory.mktemp("tank") / "tank-3d.toml"
    path.write_text(TANK)
    messages = []
    v = Viewer(str(path), port=0, log=messages.append, sim_threads=1, fps=15)
    v.messages = messages
    v.start()
    v.wait_ready(120)
    yield v
    v.stop()


def shown(viewer) -> tuple[bool, bool]:
    """(surface shown, points shown), as the scene nodes hold them."""
    nodes = viewer.nodes.nodes  # the nodes sent to viser
    surface, water = nodes.get("surface"), nodes.get("water")
    return surface is not None and surface.visible, water is not None and water.visible


def test_3d_water_shows_its_surface_by_default_and_each_display_on_demand(viewer):
    assert viewer.display.water_display == "surface"
    wait_until(lambda: shown(viewer) == (True, False), 60, "the surface in place of the points")
    node = viewer.nodes.nodes["surface"]
    v, f = np.asarray(node.vertices), np.asarray(node.faces)
    assert len(f) > 100 and f.max() < len(v)
    lo, hi = np.array(viewer.info.lower), np.array(viewer.info.upper)
    h = viewer.info.spacing
    assert np.all(v.min(axis=0) >= lo - h) and np.all(v.max(axis=0) <= hi + h)  # the water in its tank
    steps = viewer.surface.latest().step
    wait_until(lambda: viewer.surface.latest().step > steps, 30, "surfaces of later frames")
    viewer.set_display("water_display", "points")
    wait_until(lambda: shown(viewer) == (False, True), 30, "the points alone")
    viewer.set_display("water_display", "both")
    wait_until(lambda: shown(viewer) == (True, True), 30, "both")
    viewer.set_display("water_display", "surface")
    wait_until(lambda: shown(viewer) == (True, False), 30, "the surface again")
    with pytest.raises(ValueError, match="not one of points, surface, both"):
        viewer.set_display("water_display", "mesh")
    assert viewer.display.water_display == "surface"
    assert not [m for m in viewer.messages if "surface" in m]  # no failure said


def test_the_byte_cap_counts_every_websocket_the_surface_goes_to(viewer):
    # viser counts a browser from its first camera message, but streams the scene to every
    # websocket: one that never sends a camera message is sent the surface all the same
    with connect(f"ws://127.0.0.1:{viewer.port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None):
        wait_until(lambda: viewer.streams() == 1, 20, "the websocket counted")
        assert len(viewer.server.get_clients()) == 0
    wait_until(lambda: viewer.streams() == 0, 20, "the websocket gone")


def test_where_no_surface_can_be_built_the_points_show_and_the_log_says_why(viewer):
    worker = viewer.surface  # a builder that fails, in the running viewer
    real = worker.build
    worker.build = lambda points, spacing, cube: sf.Built(None, 0.001, 0.001, "RuntimeError: no surface here")
    try:
        # latest() is None until the first surface (this test may be the first on its worker's viewer)
        wait_until(lambda: (worker.latest() is not None and worker.latest().mesh is None
                            and shown(viewer) == (False, True)), 30, "the points instead")
        steps = viewer.sim.step_count
        wait_until(lambda: viewer.sim.step_count > steps + 2, 20, "steps going on")
    finally:
        worker.build = real
    wait_until(lambda: shown(viewer) == (True, False), 60, "the surface back")
    said = [m for m in viewer.messages if "surface" in m]
    assert said == ["no water surface, the points show instead: RuntimeError: no surface here"]


def test_a_bad_water_display_on_the_command_line_exits_2(capsys):
    from flowsim_app.viewer.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--water-display", "mesh"])
    assert exc.value.code == 2
    assert "--water-display" in capsys.readouterr().err


def water_pixels(image: np.ndarray) -> int:
    """Pixels of the surface's blue: blue well above red and above green."""
    img = np.asarray(image[..., :3], dtype=np.int32)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.count_nonzero((b > r + 60) & (b > g + 20)))


def test_the_surface_reaches_a_browser(viewer, tmp_path):
    """The browser draws the surface: its blue fills a good part of the view (the canvas alone, as
    the browser renders it for a Snapshot), and is gone with the points display."""
    missing = missing_browser()
    if missing is not None:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the browser tests, but {missing}")
        pytest.skip(missing)
    import imageio.v3 as iio

    viewer.set_display("particles", False)  # what is blue is the surface's, not a point's speed colour
    try:
        with chromium() as (_, new_page):
            page = new_page(viewer.url)
            page.get_by_role("button", name="Pause").wait_for(timeout=60_000)
            wait_for_clients(viewer.server, 1)
            client = next(iter(viewer.server.get_clients().values()))
            page.get_by_text("Water display", exact=True).first.wait_for(state="attached", timeout=30_000)
            wait_until(lambda: shown(viewer)[0], 60, "the surface")
            page.wait_for_timeout(2000)  # the browser has it
            image = client.get_render(height=300, width=480, transport_format="png", timeout=60)
            iio.imwrite(tmp_path / "surface.png", image)  # to look at when it fails
            with_surface = water_pixels(image)
            viewer.set_display("water_display", "points")
            wait_until(lambda: not shown(viewer)[0], 30, "the surface hidden")
            page.wait_for_timeout(2000)
            image = client.get_render(height=300, width=480, transport_format="png", timeout=60)
            iio.imwrite(tmp_path / "points-hidden.png", image)
            without = water_pixels(image)
            page.close()
    finally:
        viewer.set_display("particles", True)
        viewer.set_display("water_display", "surface")
    # the tank's water fills about a tenth of this view; nothing else in it is blue
    assert with_surface > 0.03 * 300 * 480 and without < with_surface / 20, (with_surface, without)
