"""What a sweep's worker runs for a chart point: one measure of flowsim_core.validation, by name,
on one numba thread.

One thread per point: the pool runs as many points at once as it has workers, so each point's
cost is that of a single core, and points do not oversubscribe the cores they share. A run that
blows up (flowsim_core.guard's test) is a result too: `failed`, with the reason, and its cost
until then.
"""

from __future__ import annotations

import numba

from flowsim_core import validation

MEASURES = ("water_flow", "hydrostatic_column", "smoke_flow", "flame", "ring_speed", "smoke_flow_3d")


def measure(fn: str, scene: str, **kwargs) -> dict:
    if fn not in MEASURES:
        raise ValueError(f"unknown measure {fn!r} (known: {', '.join(MEASURES)})")
    numba.set_num_threads(1)
    try:
        return getattr(validation, fn)(scene, **kwargs)
    except validation.Blowup as exc:
        return {**exc.cost, "failed": str(exc)}
