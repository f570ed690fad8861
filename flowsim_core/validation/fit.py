"""Comparing runs: the relative L2 distance of two fields, and the order of convergence.

Self-convergence against a fine run: the order is the slope of log(error) against log(x) (x a
step dt or a spacing h), least squares over the runs at x > x_ref. It reads the fine run as exact,
so its own error biases the slope at the points nearest it: upward where the errors of the two
runs point the same way (a first-order error measured at 2 x_ref is 1 - 1/2 of the run's own,
against 1 - 1/8 at 8 x_ref: the slope over 2, 2.8 and 4 x_ref reads 1.5 for a true 1), not at all
where they are uncorrelated (collisions, emitters and sinks act at whole clocks: their errors have
no sign that follows dt). Either way, an error at the noise floor (a chaotic flow's, measured by the
reference's twin) has no order left to show.
"""

from __future__ import annotations

import math

import numpy as np


def relative_l2(field, reference) -> float:
    """||field - reference|| / ||reference||."""
    a, b = np.asarray(field, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"fields of shapes {a.shape} and {b.shape} cannot be compared")
    norm = float(np.linalg.norm(b))
    return float(np.linalg.norm(a - b)) / norm if norm > 0 else math.inf


def fit_order(x, errors) -> tuple[float, float]:
    """(p, C) of errors ~ C x^p, least squares in log-log; (nan, nan) with fewer than two usable
    points (e > 0, distinct x)."""
    x, e = np.asarray(x, dtype=np.float64), np.asarray(errors, dtype=np.float64)
    keep = (x > 0) & (e > 0) & np.isfinite(e)
    if len(np.unique(x[keep])) < 2:
        return math.nan, math.nan
    p, log_c = np.polyfit(np.log(x[keep]), np.log(e[keep]), 1)
    return float(p), float(math.exp(log_c))
