"""3D smoke and fire as splats, rings as loops (app/viewer/splats.py): the merge keeps the smoke and
the budget, the buffer is viser's layout at a fixed size, the loops are closed and coloured by sense."""

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from flowsim_app.viewer.data import DisplaySettings, View
from flowsim_app.viewer.drawing import EDDY_CCW, EDDY_CW, EDDY_FIXED
from flowsim_app.viewer.frame import StepClock, make_frame
from flowsim_app.viewer.live_panel import BuildNote
from flowsim_app.viewer.nodes import SceneNodes
from flowsim_app.viewer.splats import SPOKES, SplatBuffer, merge_to_budget, opacity, ring_loops, split_budget
from tests import viser_internals as vi

F32 = 2.0**-24  # float32's unit round-off: the splats' amounts are float32


def clouds(rng):
    """Particle sets of awkward shapes: a blob, a line, a sheet, one point, two far clusters."""
    n = 5000
    blob = rng.normal(size=(n, 3)) * [0.3, 1.0, 0.2]
    line = np.outer(rng.uniform(0, 2, n), [1.0, 0.5, 0.0])
    sheet = np.c_[rng.uniform(0, 1, n), rng.uniform(0, 3, n), np.zeros(n)]
    point = np.tile([[0.2, 0.4, 0.6]], (n, 1))
    clusters = np.r_[rng.normal(size=(n // 2, 3)) * 1e-3, 50.0 + rng.normal(size=(n - n // 2, 3)) * 1e-3]
    return {"blob": blob, "line": line, "sheet": sheet, "point": point, "clusters": clusters}


@pytest.mark.parametrize("budget", [1, 7, 100, 1999, 4999])
def test_the_merge_keeps_the_total_and_the_budget(budget):
    rng = np.random.default_rng(1)
    for name, x in clouds(rng).items():
        m = rng.uniform(0.05, 3.0, len(x))
        s = merge_to_budget(x, m, budget, base_size=0.01)
        assert 1 <= len(s.amount) <= budget, name
        assert s.centres.shape == (len(s.amount), 3) and s.size.shape == s.amount.shape
        # the sum over cells is exact in float64; each amount is then rounded once to float32
        assert abs(s.amount.sum(dtype=np.float64) - m.sum()) <= 2 * F32 * m.sum(), name
        assert np.all(s.size >= 0.01 * (1 - F32)), name  # never smaller than a particle
        # every splat lies within the particles' box (a centroid is a convex combination)
        lo, hi = x.min(axis=0), x.max(axis=0)
        slack = 1e-6 * max(float((hi - lo).max()), 1.0)
        assert np.all(s.centres >= lo - slack) and np.all(s.centres <= hi + slack), name


def test_particles_that_fit_are_one_splat_each():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1, (300, 3))
    m = rng.uniform(0.1, 1, 300)
    colours = rng.integers(0, 256, (300, 3), dtype=np.uint8)
    s = merge_to_budget(x, m, 300, base_size=0.02, colours=colours)
    np.testing.assert_array_equal(s.centres, x.astype(np.float32))
    np.testing.assert_array_equal(s.amount, m.astype(np.float32))
    np.testing.assert_array_equal(s.colours, colours)
    assert np.all(s.size == np.float32(0.02))


def test_a_merged_splat_sits_at_its_cells_centroid_with_its_spread():
    # two tight pairs 10 m apart and a budget of 2: each pair is one cell
    x = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [10.0, 10.0, 10.0], [10.0, 10.02, 10.0]])
    m = np.array([1.0, 3.0, 2.0, 2.0])
    colours = np.array([[255, 0, 0], [0, 0, 255], [10, 20, 30], [30, 40, 50]], np.uint8)
    s = merge_to_budget(x, m, 2, base_size=0.0, colours=colours)
    order = np.argsort(s.centres[:, 0])
    c, a, size, rgb = s.centres[order], s.amount[order], s.size[order], s.colours[order]
    np.testing.assert_allclose(c, [[0.0075, 0, 0], [10.0, 10.01, 10.0]], atol=1e-6)  # float32 of 10 m: 1e-6
    np.testing.assert_array_equal(a, [4.0, 4.0])
    # the colour weighted by density: (1 x 255, 0, 3 x 255) / 4, rounded
    np.testing.assert_array_equal(rgb, [[64, 0, 191], [20, 30, 40]])
    # a splat's variance covers its particles' spread: mean square distance from the centroid / 3
    spread = (1 * 0.0075**2 + 3 * 0.0025**2) / 4 / 3
    assert size[0] ** 2 >= spread * (1 - 1e-5)


def test_no_density_and_non_finite_particles_draw_nothing():
    x = np.array([[0.0, 0, 0], [1, 1, 1], [np.nan, 0, 0], [2, 2, np.inf]])
    s = merge_to_budget(x, np.array([0.0, 2.0, 5.0, 5.0]), 10)
    np.testing.assert_array_equal(s.centres, [[1, 1, 1]])
    np.testing.assert_array_equal(s.amount, [2.0])


def test_the_buffer_is_vipers_layout_at_a_fixed_size():
    rng = np.random.default_rng(3)
    buf = SplatBuffer(64)
    for k in (40, 64, 3, 0):
        centres = rng.uniform(-2, 2, (k, 3))
        size = rng.uniform(0.01, 0.2, k)
        rgb = rng.integers(0, 256, (k, 3), dtype=np.uint8)
        alpha = rng.uniform(0, 1, k)
        out = buf.fill(centres, size, rgb, alpha)
        assert out.shape == (64, 8) and out.dtype == np.uint32 and out is buf.buffer
        # byte for byte what viser packs for the same K splats (its handle's own packing)
        cov = np.zeros((k, 3, 3))
        cov[:, [0, 1, 2], [0, 1, 2]] = (size.astype(np.float32) ** 2)[:, None]
        ref = vi.packed_splats(centres, cov, rgb, np.rint(255 * alpha.astype(np.float32))[:, None].astype(np.uint8))
        np.testing.assert_array_equal(out[:k], ref)
        # the rest: opacity 0, the browser's shader drops them
        assert np.all(out[k:] == 0)
    with pytest.raises(ValueError, match="exceed"):
        buf.fill(np.zeros((65, 3)), np.zeros(65), np.zeros((65, 3), np.uint8), np.zeros(65))


def test_opacity_grows_with_the_amount_and_composites_as_the_particles_would():
    amount = np.linspace(0, 50, 200)
    a = opacity(amount, np.full(200, 0.03), reference_amount=1.0, reference_size=0.03, reference_opacity=0.2)
    assert a[0] == 0 and np.all(np.diff(a) > 0) and np.all(a < 1)
    # n reference particles in one splat of their size: 1 - (1 - 0.2)^n, as n splats stacked
    for n in (1, 2, 5):
        assert opacity([n], [0.03], 1.0, 0.03, 0.2)[0] == pytest.approx(1 - 0.8**n, rel=1e-6)  # float32
    # the same smoke spread over twice the width: a quarter of the optical depth
    assert opacity([1.0], [0.06], 1.0, 0.03, 0.2)[0] == pytest.approx(1 - 0.8**0.25, rel=1e-6)


def ring(centre, radius, m, clockwise=False):
    theta = 2 * math.pi * np.arange(m) / m * (-1 if clockwise else 1)
    return np.c_[centre[0] + radius * np.cos(theta), centre[1] + radius * np.sin(theta), np.full(m, centre[2])]


def test_ring_loops_are_closed_and_coloured_by_sense():
    # in the plane z = 1 seen with z up: anticlockwise with gamma > 0 travels up (red); the same
    # ring listed clockwise with gamma > 0 travels down (blue); clockwise with gamma < 0, up (red)
    rings = [ring((0, 0, 1), 0.5, 12), ring((2, 0, 1), 0.3, 8, clockwise=True), ring((4, 0, 1), 0.3, 9, clockwise=True),
             ring((6, 0, 1), 0.4, 10)]
    nodes = np.concatenate(rings)
    start = np.cumsum([0] + [len(r) for r in rings])
    gamma = np.array([0.1, 0.1, -0.1, 0.2])
    fixed = np.array([False, False, False, True])
    segs, cols = ring_loops(nodes, start, gamma, fixed)
    loops = sum(len(r) for r in rings)
    assert segs.shape == (loops + SPOKES, 2, 3) and cols.shape == segs.shape and cols.dtype == np.uint8
    for r, first in zip(rings, start[:-1]):
        loop = segs[first:first + len(r)]
        np.testing.assert_array_equal(loop[:, 0], r.astype(np.float32))  # each node starts a segment ...
        np.testing.assert_array_equal(loop[:, 1], np.roll(r, -1, axis=0).astype(np.float32))  # ... ends at the next
    expected = [EDDY_CCW, EDDY_CW, EDDY_CCW, EDDY_FIXED]
    for r, first, colour in zip(rings, start[:-1], expected):
        assert np.all(cols[first:first + len(r)] == colour)
    # the fixed ring's spokes: diameters through its centre (6, 0, 1), black
    spokes = segs[loops:]
    np.testing.assert_allclose(spokes.mean(axis=1), np.tile([6.0, 0.0, 1.0], (SPOKES, 1)), atol=1e-6)
    assert np.all(cols[loops:] == EDDY_FIXED)
    # a ring turned over (up = -z) swaps red and blue
    _, flipped = ring_loops(nodes, start, gamma, fixed, up=(0, 0, -1))
    assert np.all(flipped[:12] == EDDY_CW) and np.all(flipped[12:20] == EDDY_CCW)


def test_a_weak_ring_is_paler_and_no_rings_draw_nothing():
    r = ring((0, 0, 0), 1.0, 16)
    _, strong = ring_loops(r, [0, 16], [1.0], [False], strength=[1.0])
    _, weak = ring_loops(r, [0, 16], [1.0], [False], strength=[0.2])
    assert np.all(weak[0, 0].astype(int) >= strong[0, 0]) and np.any(weak[0, 0] > strong[0, 0])
    segs, cols = ring_loops(np.zeros((0, 3)), [0], [], [])
    assert segs.shape == (0, 2, 3) and cols.shape == (0, 2, 3)


# ------------------------------------------------------------------------------------------------
# a 3D frame (frame.make_frame) and its nodes (nodes.SceneNodes), from hand-made states


def fake_3d_sim(n_smoke=30_000, n_fire=500, seed=4):
    """A 3D simulation's face as the viewer reads it: smoke, fire and rings (ring_params.RingState's
    rows), no water."""
    rng = np.random.default_rng(seed)
    rings = [ring((0, 0, 0.5), 0.2, 24), ring((0, 0, 0.8), 0.15, 16, clockwise=True)]
    eddies = SimpleNamespace(nodes=np.concatenate(rings), ring_start=np.array([0, 24, 40]), gamma=np.array([0.05, 0.05]),
                             delta=np.array([0.02, 0.015]), radius=np.array([0.2, 0.15]), strength=np.array([1.0, 0.5]),
                             fixed=np.array([False, True]), ids=np.array([0, 1]), split_refused=0)
    ledger = SimpleNamespace(emitted=1.0, present=1.0, dissipated=0.0, removed=0.0, left_domain=0.0)
    smoke = SimpleNamespace(positions=rng.normal(size=(n_smoke, 3)) * 0.1 + [0, 0, 0.5],
                            density=rng.uniform(0.1, 1.0, n_smoke), velocity=np.zeros((n_smoke, 3)),
                            ids=np.arange(n_smoke), eddies=eddies, ledger=ledger)
    fire = SimpleNamespace(positions=rng.normal(size=(n_fire, 3)) * 0.05, velocities=np.zeros((n_fire, 3)),
                           pressure=rng.uniform(0, 15, n_fire), eddies=None)
    palette = np.array([[200, 30, 10], [250, 200, 40], [255, 255, 240]], np.uint8)
    # the smoke's rings are born to travel down (-z): the first ring, travelling up, is against it
    params = {"smoke": SimpleNamespace(particle_density=1.0, repulsion_radius=0.02, eddies=SimpleNamespace(axis=(0, 0, -1))),
              "fire": SimpleNamespace(radius=0.03, eddies=None)}
    scene = SimpleNamespace(dimension=3, models_params=params, models=("smoke", "fire"))
    return SimpleNamespace(scene=scene, water=None, smoke=smoke, fire=fire, eddies=eddies, step_count=3, time=0.05,
                           dt=1 / 60, obstacles=(), fire_colours=lambda: palette[(fire.pressure // 5).astype(int)],
                           ring_states=lambda: {"smoke": eddies})


def test_a_3d_frame_carries_splats_within_the_budget_and_rings():
    sim = fake_3d_sim()
    f = make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter(), splat_budget=9000)
    smoke_budget, fire_budget = split_budget(9000, True, True)
    assert smoke_budget + fire_budget == 9000
    assert f.smoke_image is None and f.eddies is None and f.fire_pos is None
    s = f.smoke_splats
    assert len(s.amount) <= smoke_budget and s.centres.dtype == np.float32
    assert abs(s.amount.sum(dtype=np.float64) - sim.smoke.density.sum()) <= 2 * F32 * sim.smoke.density.sum()
    fire = f.fire_splats  # 500 fire particles fit their 3000: one splat each, in the palette
    np.testing.assert_array_equal(fire.colours, sim.fire_colours())
    np.testing.assert_array_equal(f.rings[0], sim.eddies.nodes.astype(np.float32))
    assert f.rings[5] == (0.0, 0.0, -1.0)  # the smoke's table's ring axis: its rings are those shown
    assert f.stats["eddies"] == 2 and f.stats["fixed"] == 1 and f.measures["eddies"] == 2.0
    hidden = make_frame(sim, gen=1, serial=1, obstacles=(), clock=StepClock(), now=time.perf_counter(), smoke_image=False)
    assert hidden.smoke_splats is None and hidden.smoke_image is None  # the smoke layer hidden: nothing merged


def test_the_3d_nodes_are_made_once_and_refilled_at_a_fixed_size():
    import viser

    sim = fake_3d_sim()
    server = viser.ViserServer(port=0, verbose=False)
    try:
        display = DisplaySettings()
        display.splat_budget = 6000
        nodes = SceneNodes(server, display, BuildNote())
        info = SimpleNamespace(gen=1, dimension=3, models=("smoke", "fire"), lower=(-1, -1, 0), upper=(1, 1, 1.5),
                               open_faces=(), spacing=0.02, speed_scale=1.0, scene=sim.scene, has_eddies=True,
                               view=View("+z", (3, 3, 2), (0, 0, 0.5), (0, 0, 1), 0.9), min_extent=2.0, name="fake")
        handles = {}
        for _ in range(3):
            sim.smoke.positions += 0.01  # the smoke moves; the number of splats may change, the buffer not
            f = make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter(),
                           splat_budget=int(display.splat_budget))
            nodes.show(f, info)
            for name in ("smoke", "fire", "eddies"):
                handles.setdefault(name, nodes.nodes[name])
                assert nodes.nodes[name] is handles[name]  # made once, then updated
        smoke_budget, fire_budget = split_budget(6000, True, True)
        assert nodes.nodes["smoke"].buffer.shape == (smoke_budget, 8)
        assert nodes.nodes["fire"].buffer.shape == (fire_budget, 8)
        k = len(f.smoke_splats.amount)
        alpha = nodes.nodes["smoke"].buffer[:, 7:8].view(np.uint8)[:, 3]
        assert np.all(alpha[k:] == 0) and np.any(alpha[:k] > 0)
        segs = nodes.nodes["eddies"].points
        assert segs.shape == (24 + 16 + SPOKES, 2, 3)
        # what the stream paces its frames by: every array this frame sent, 32 bytes a splat of each
        # fixed-size buffer, and the rings' segments and colours
        sent = 32 * (smoke_budget + fire_budget) + segs.nbytes + nodes.nodes["eddies"].colors.nbytes
        assert nodes.frame_bytes == sent
        assert np.all(nodes.nodes["eddies"].colors[:24] == EDDY_CW)  # against the scene's ring axis: blue
        # a layer hidden: its node hidden, nothing refilled
        display.fire = False
        nodes.show(make_frame(sim, gen=1, serial=0, obstacles=(), clock=StepClock(), now=time.perf_counter()), info)
        assert not nodes.nodes["fire"].visible and nodes.nodes["smoke"].visible
        rings = nodes.nodes["eddies"].points.nbytes + nodes.nodes["eddies"].colors.nbytes
        assert nodes.frame_bytes == nodes.nodes["smoke"].buffer.nbytes + rings  # a hidden layer sends nothing
    finally:
        server.stop()


def test_a_3d_scene_without_water_is_seen_with_y_up():
    # smoke and fire rise along +y (flowsim_core.fire's buoyancy, the rings' default axis); no water, no gravity
    from flowsim_app.viewer.drawing import scene_view

    v = scene_view(3, (0.0, 0.0, -1.0), (4.0, 3.0, 1.0))
    assert v.up == "+y" and v.up_vector == (0.0, 1.0, 0.0) and v.position[1] > v.look_at[1]


# ------------------------------------------------------------------------------------------------
# a live viewer on a 3D smoke scene (vortex-ring: 6000 smoke particles, one ring)


@pytest.fixture(scope="module")
def ring_viewer():
    from flowsim_app.viewer import Viewer

    v = Viewer("vortex-ring", port=0, log=lambda m: None, sim_threads=1, fps=15).start()
    v.wait_ready(120)
    yield v
    v.stop()


def test_a_3d_smoke_scene_shows_splats_and_a_ring_made_once(ring_viewer):
    from viser import GaussianSplatHandle, LineSegmentsHandle

    from tests.browser import wait_until

    v = ring_viewer
    nodes, stream = v.nodes, v.stream  # the nodes sent to viser, the frames published
    v.requests.play(True)
    wait_until(lambda: {"smoke", "eddies"} <= set(nodes.nodes), 60, "the smoke and ring nodes")
    smoke, ring_node = nodes.nodes["smoke"], nodes.nodes["eddies"]
    assert isinstance(smoke, GaussianSplatHandle) and isinstance(ring_node, LineSegmentsHandle)
    step = stream.latest().step
    wait_until(lambda: stream.latest().step > step + 5, 60, "frames")
    assert nodes.nodes["smoke"] is smoke and nodes.nodes["eddies"] is ring_node  # updated, never rebuilt
    budget = int(v.display.splat_budget)
    assert smoke.buffer.shape == (budget, 8)  # the smoke alone: the whole budget, whatever the count
    alpha = smoke.buffer[:, 7:8].view(np.uint8)[:, 3]
    assert np.count_nonzero(alpha) == len(v.sim.smoke.positions) == 6000  # the puff fits: a splat a particle
    assert ring_node.points.shape == (len(v.sim.eddies.nodes), 2, 3)  # one loop, a segment a node
    # the smoke hidden: its node goes invisible and the frames carry no splats (none are merged)
    v.set_display("smoke", False)
    wait_until(lambda: not smoke.visible and stream.latest().smoke_splats is None, 30, "the smoke hidden")
    v.set_display("smoke", True)
    wait_until(lambda: smoke.visible and stream.latest().smoke_splats is not None, 30, "the smoke shown again")
    # a smaller budget: the particles are merged into it, the node gets a buffer of that size
    v.set_display("splat_budget", 2000)
    wait_until(lambda: nodes.nodes["smoke"].buffer.shape == (2000, 8), 30, "the buffer at the new budget")
    s = stream.latest().smoke_splats
    assert len(s.amount) <= 2000 and nodes.nodes["smoke"] is smoke
    v.set_display("splat_budget", 20_000)
    v.requests.play(False)


def test_the_smoke_splats_draw_in_a_browser(ring_viewer):
    from flowsim_app.viewer import on_white
    from tests.browser import chromium, missing_browser, wait_for_clients, wait_until

    if missing_browser():
        pytest.skip(missing_browser())
    v = ring_viewer
    with chromium(viewport=(480, 360)) as (_, new_page):
        new_page(v.url)
        wait_for_clients(v.server, 1, timeout=60)
        client = next(iter(v.server.get_clients().values()))
        view = v.info.view
        client.camera.position, client.camera.look_at = view.position, view.look_at  # the scene's own view

        def render():
            time.sleep(2.0)  # the frame reaches the browser, its splats sorted
            return on_white(client.get_render(height=360, width=480, transport_format="png", timeout=60)).astype(int)

        v.set_display("smoke", True)
        v.set_display("walls", False)
        v.set_display("eddies", False)
        wait_until(lambda: v.nodes.nodes["smoke"].visible, 30, "the smoke shown")
        shown = render()
        v.set_display("smoke", False)
        wait_until(lambda: not v.nodes.nodes["smoke"].visible, 30, "the smoke hidden")
        hidden = render()
        v.set_display("smoke", True)
        v.set_display("walls", True)
        v.set_display("eddies", True)
    # hidden, nothing but the white background; shown, the puff: a grey patch of some hundreds of
    # pixels (4751 seen at 480 x 360: the ring of smoke is ~0.3 m across, ~1.5 m away), never black
    grey = np.abs(shown - hidden).max(axis=2) > 8
    assert np.count_nonzero(hidden < 250) == 0
    assert 300 < np.count_nonzero(grey) < 0.25 * grey.size
    assert shown.min() > 40  # translucent: no splat stacks to black


def test_the_splat_budget_control_refuses_what_is_out_of_its_range(tmp_path):
    from tests.test_viewer_controls import build, refusals, requests

    controls, viewer, gui = build(tmp_path, "vortex-ring", named=True)
    budget = gui.find("Splats (smoke and fire)")
    assert budget.value == 20_000.0 and isinstance(budget.value, float)
    for bad in (1e9, 10.0, math.nan, -5.0, "20000"):
        budget.fire(bad)
        assert budget.value == 20_000.0
    assert len(refusals(viewer)) == 5 and requests(viewer) == []
    budget.fire(5000.0)
    assert viewer.sent[-1][:2] == ("set_display", ("splat_budget", 5000.0))
    # a 2D scene has no such control: its smoke is an image
    _, _, gui_2d = build(tmp_path, "cigarette", named=True)
    assert not any(h.label == "Splats (smoke and fire)" for h in gui_2d.handles)
