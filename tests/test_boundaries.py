"""Rule (d) for every model: walls reflect, open faces let particles leave, obstacles go last."""

import numpy as np
import pytest

from flowsim_core.boundaries import collide
from flowsim_core.domain import Domain
from flowsim_core.obstacles import Obstacle, ObstacleSet

BOX = Domain((0.0, 0.0), (1.0, 1.0), ("x+",))


@pytest.mark.parametrize("obstacles", [None, ObstacleSet([])])
def test_a_wall_reflects_and_an_open_face_lets_go(obstacles):
    x_old = np.array([[0.1, 0.5], [0.9, 0.5], [0.5, 0.5]])
    x_new = np.array([[-0.2, 0.5], [1.3, 0.5], [0.5, 0.6]])
    v = np.array([[-3.0, 0.0], [4.0, 0.0], [0.0, 1.0]])
    skin, e = 0.01, 0.5
    left, hits = collide(BOX, obstacles, x_old, x_new, v, skin, e)
    np.testing.assert_array_equal(left, [False, True, False])
    assert hits == 0
    # the mirror image of the overshoot past the skin, scaled by the restitution
    assert x_new[0, 0] == pytest.approx(skin + e * (skin + 0.2))
    assert v[0, 0] == pytest.approx(1.5)
    np.testing.assert_array_equal(x_new[1:], [[1.3, 0.5], [0.5, 0.6]])  # left as it was, and untouched
    np.testing.assert_array_equal(v[2], [0.0, 1.0])


def test_walls_then_obstacles_leave_no_particle_inside_and_none_tunnels():
    cyl = Obstacle.from_file("assets/meshes/cylinder.stl", dimension=2, spacing=0.02, translate=(0.75, 0.5), scale=0.3)
    obstacles = ObstacleSet([cyl])
    closed = Domain((0.0, 0.0), (1.0, 1.0), ())
    rng = np.random.default_rng(3)
    x_old = rng.random((4000, 2))
    x_old = x_old[obstacles.signed_distance(x_old) > 0.01]
    v = rng.normal(0.0, 1.0, x_old.shape)
    x_new = x_old + 0.4 * v  # long steps: many cross a wall, or the whole cylinder (0.3 m across)
    # paths straight through the cylinder's middle, ending beyond it
    across = (x_old[:, 0] < 0.55) & (x_new[:, 0] > 0.95) & (np.abs(x_old[:, 1] - 0.5) < 0.05) & (np.abs(x_new[:, 1] - 0.5) < 0.05)
    assert across.any()
    left, hits = collide(closed, obstacles, x_old.copy(), x_new, v, 1e-3, 1.0)
    assert not left.any()  # no open face
    assert hits > 100
    assert not obstacles.exact_inside(x_new).any()
    assert obstacles.signed_distance(x_new).min() > 0
    assert (x_new[across, 0] < 0.6).all()  # turned back at the cylinder, not through it


def corner_plate():
    """A plate at 45 degrees near the floor of a closed 0.1 m x 0.05 m box: its face x + y = 0.07
    (less half its thickness) turns a particle moving +x straight down, towards the floor."""
    from flowsim_core.stability_cases import plate_obstacle

    return ObstacleSet([plate_obstacle(0.00125, 0.0025, centre=(0.06, 0.01), angle_deg=45.0)])


def test_a_particle_bounced_off_an_obstacle_towards_a_wall_ends_inside_the_box_and_clear_of_the_obstacle():
    obstacles = corner_plate()
    closed = Domain((0.0, 0.0), (0.1, 0.05), ())
    x_old = np.array([[0.040, 0.006], [0.040, 0.030], [0.020, 0.020]])
    v = np.array([[300.0, 0.0], [300.0, 0.0], [1.0, 1.0]])
    x_new = x_old + 1e-4 * v  # the first: 3 cm towards the plate, 1 cm above the floor
    untouched = x_new[2].copy()
    skin = 1e-3
    left, hits = collide(closed, obstacles, x_old, x_new, v, skin, 1.0)
    assert not left.any() and hits == 2
    # the box, skin included (the walls' own guarantee), and clear of the plate (the obstacles')
    assert (x_new >= skin).all() and (x_new <= np.array([0.1, 0.05]) - skin).all()
    assert obstacles.signed_distance(x_new).min() > 0 and not obstacles.exact_inside(x_new).any()
    # the plate's reflection: +x becomes -y (v - 2 (v.n) n, n = -(1, 1)/sqrt 2); the floor then
    # turns it up again, elastic, so the speed is kept
    assert v[0, 1] > 0 and np.hypot(*v[0]) == pytest.approx(300.0, rel=1e-9)
    np.testing.assert_array_equal(x_new[2], untouched)  # no wall, no obstacle: not moved


def test_strays_are_the_particles_the_walls_would_move():
    from flowsim_core.domain import wall_stray

    lower, upper, open_mask = BOX.arrays()
    x = np.array([[0.5, 0.5], [0.0005, 0.5], [0.5, 1.2], [1.3, 0.5], [0.5, -0.1]])
    found = [wall_stray(x, i, lower, upper, open_mask, 1e-3) for i in range(len(x))]
    # within the skin of a wall, or beyond one, is a stray; beyond x+, which is open, it has left
    assert found == [(False, False), (False, True), (False, True), (True, False), (False, True)]


def test_the_walls_are_met_in_the_obstacles_pass_only_where_there_are_obstacles():
    # boundaries.collide runs the walls alone without obstacles; asked to meet them in an empty
    # set's pass, which has no kernel to run, the set refuses rather than skip the walls
    lower, upper, open_mask = BOX.arrays()
    x = np.array([[-0.2, 0.5]])
    with pytest.raises(ValueError, match="with no obstacles, use domain.collide_walls"):
        ObstacleSet([], dimension=2).collide_flags(x, x.copy(), np.zeros_like(x), 0.01,
                                                   walls=(lower, upper, open_mask, 0.01, 4, np.zeros(1, bool)))
