"""The dam break against Martin & Moyce's (1952) measured surge fronts (assets/reference)."""

import numpy as np

from flowsim_core.validation import dam_break_errors, dam_break_front


def test_dam_break_2d_front_tracks_the_experiment():
    T, Z, _ = dam_break_front("dam-break-2d", [])
    rel = np.array([(zm - z) / z for _, _, z, zm in dam_break_errors(T, Z)])
    # The goal is 10 % at every measured T <= 3; the calibrated scene reaches 14.2 % at worst (the
    # front leaves early and then runs a little slow: README, Validation). This bound guards that
    # figure against regressions with 2 points of slack for platform round-off in a chaotic flow;
    # the mean error shows the curve is not merely shifted.
    assert np.abs(rel).max() < 0.162
    assert abs(rel.mean()) < 0.06
    # and the front always advances
    assert np.all(np.diff(Z[::20]) >= -1e-9)
