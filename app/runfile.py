"""The `.npz` file `flowsim run` writes, byte for byte reproducible.

numpy's own `savez` stamps each member with the current time, so two identical runs would differ;
this writer fixes the timestamps, so the same scene, seed and settings give identical files.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

FIXED_TIME = (1980, 1, 1, 0, 0, 0)


class FrameRecorder:
    """Collects saved frames; `arrays()` concatenates them (per-frame `counts` split them)."""

    def __init__(self):
        self.t: list[float] = []
        self.counts: list[int] = []
        self.positions: list[np.ndarray] = []
        self.velocities: list[np.ndarray] = []
        self.ids: list[np.ndarray] = []

    def add(self, sim) -> None:
        self.t.append(sim.time)
        water = sim.water
        if water is None:
            dim = sim.scene.dimension
            self.counts.append(0)
            self.positions.append(np.zeros((0, dim), np.float32))
            self.velocities.append(np.zeros((0, dim), np.float32))
            self.ids.append(np.zeros(0, np.int64))
            return
        order = np.argsort(water.ids, kind="stable")  # saved in order of birth, not of cell
        self.counts.append(water.count)
        self.positions.append(water.positions[order].astype(np.float32))
        self.velocities.append(water.velocities[order].astype(np.float32))
        self.ids.append(water.ids[order])

    def arrays(self, sim) -> dict[str, np.ndarray]:
        return {
            "t": np.array(self.t, dtype=np.float64),
            "counts": np.array(self.counts, dtype=np.int64),
            "positions": np.concatenate(self.positions),
            "velocities": np.concatenate(self.velocities),
            "ids": np.concatenate(self.ids),
            "params": np.array(json.dumps(sim.resolved_params(), sort_keys=True)),
            "obstacles": np.array(json.dumps(sim.obstacle_records(), sort_keys=True)),
        }


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, array in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())
    tmp.replace(path)  # a run that fails half way never leaves a truncated file under the name
