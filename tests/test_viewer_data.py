"""Plain data between the viewer's threads (app/viewer/data.py): the display settings refuse what
no panel could show."""

import math

import numpy as np
import pytest

from flowsim_app.viewer.data import DISPLAY_RANGES, DisplaySettings


@pytest.mark.parametrize("attr, bad", [
    ("point_scale", 50.0), ("point_scale", math.nan), ("point_scale", -1.0), ("point_scale", "1"),
    ("trail_length", 500), ("trail_length", math.inf), ("trail_length", True), ("trail_length", None),
    ("trails", 1), ("walls", "false"), ("no_such_setting", True),
])
def test_a_display_setting_out_of_range_or_of_the_wrong_type_is_refused_and_kept(attr, bad):
    """Before: point size 50 or trail length 500 was stored, and every panel built after it broke."""
    d = DisplaySettings()
    before = DisplaySettings()
    with pytest.raises(ValueError):
        setattr(d, attr, bad)
    assert d == before


def test_a_display_setting_within_range_is_stored_as_its_type():
    d = DisplaySettings()
    d.trail_length, d.point_scale, d.walls = np.int64(120), 0.2, np.bool_(False)
    assert (d.trail_length, d.point_scale, d.walls) == (120.0, 0.2, False) and type(d.walls) is bool
    lo, hi = DISPLAY_RANGES["trail_length"]
    assert lo <= DisplaySettings().trail_length <= hi
