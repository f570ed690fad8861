"""Measures of a running scene, for charts, tests and validation: the dam break's surge front and
the experiment it is checked against (Martin & Moyce 1952)."""

from __future__ import annotations

import csv
from dataclasses import dataclass

import numpy as np

from .scenes import assets_root


def surge_front(positions: np.ndarray, wall: float = 0.0, axis: int = 0, quantile: float = 0.995) -> float:
    """Distance of a dam-break surge front from the wall the column stood against (m).

    The front is the `quantile` of the particles' distances from the wall, not the maximum: a few
    particles thrown ahead of the front (spray) would otherwise set it, where the experiment read
    the leading edge of the water itself. The quantile is fixed here, before any comparison.
    """
    if len(positions) == 0:
        return 0.0
    return float(np.quantile(positions[:, axis] - wall, quantile))


@dataclass(frozen=True)
class SurgeSeries:
    name: str
    T: np.ndarray  # t * sqrt(2 g / a)
    Z: np.ndarray  # front / a


def martin_moyce() -> list[SurgeSeries]:
    """Martin & Moyce (1952) surge fronts for a column of width a and height 2a (assets/reference)."""
    path = assets_root() / "reference" / "martin_moyce_1952.csv"
    rows: dict[str, list[tuple[float, float]]] = {}
    with open(path) as f:
        for row in csv.DictReader(line for line in f if not line.startswith("#")):
            rows.setdefault(row["series"], []).append((float(row["T"]), float(row["Z"])))
    return [SurgeSeries(k, np.array([t for t, _ in v]), np.array([z for _, z in v])) for k, v in rows.items()]
