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
    """Collects saved frames; `arrays()` concatenates them (per-frame `*counts` split them)."""

    def __init__(self):
        self.t: list[float] = []
        self.frames: dict[str, list[np.ndarray]] = {}
        self.nbytes = 0  # held so far (the caller caps it)

    def _put(self, key: str, value: np.ndarray) -> None:
        self.frames.setdefault(key, []).append(value)
        self.nbytes += value.nbytes

    def add(self, sim) -> None:
        # float32 storage: a speed below 1e-38 m/s is stored as a denormal or 0, as it should be
        with np.errstate(under="ignore"):
            self._add(sim)

    def _add(self, sim) -> None:
        self.t.append(sim.time)
        dim = sim.scene.dimension
        water = sim.water
        if water is not None:
            order = np.argsort(water.ids, kind="stable")  # saved in order of birth, not of cell
            x, v, ids = water.positions[order], water.velocities[order], water.ids[order]
        else:
            x, v, ids = np.zeros((0, dim)), np.zeros((0, dim)), np.zeros(0, np.int64)
        self._put("counts", np.array([len(x)]))
        self._put("positions", x.astype(np.float32))
        self._put("velocities", v.astype(np.float32))
        self._put("ids", ids)
        if sim.smoke is not None:
            smoke = sim.smoke
            grid = sim.density_grid() if dim == 3 else sim.density_image()[0]  # (nz, ny, nx) or (ny, nx)
            self._put("density", grid.astype(np.float32)[None])
            self._put("smoke_counts", np.array([len(smoke.positions)]))
            self._put("smoke_positions", smoke.positions.astype(np.float32))
            self._put("smoke_density", smoke.density.astype(np.float32))
            lg = smoke.ledger
            self._put("ledger", np.array([[lg.emitted, lg.present, lg.dissipated, lg.removed, lg.left_domain]]))
        if sim.fire is not None:
            self._put("fire_counts", np.array([len(sim.fire.positions)]))
            self._put("fire_positions", sim.fire.positions.astype(np.float32))
            self._put("fire_pressure", sim.fire.pressure.astype(np.float32))
        # every eddy field, named by its model: the smoke's as `eddies`, the flame's as `fire_eddies`
        for prefix, model in (("", sim.smoke), ("fire_", sim.fire)):
            if model is not None:
                self._put_eddies(prefix, model.eddies)

    def _put_eddies(self, prefix: str, eddies) -> None:
        if hasattr(eddies, "ring_start"):  # vortex rings (3D), in order of birth
            self._put(f"{prefix}ring_counts", np.array([eddies.count]))
            self._put(f"{prefix}ring_sizes", eddies.sizes().astype(np.int64))
            self._put(f"{prefix}ring_nodes", eddies.nodes.astype(np.float64))
            self._put(f"{prefix}ring_params", np.column_stack([
                eddies.gamma * eddies.strength, eddies.delta, eddies.fixed.astype(np.float64)]).reshape(-1, 3))
            return
        self._put(f"{prefix}eddy_counts", np.array([len(eddies.radius)]))
        self._put(f"{prefix}eddies", np.column_stack([
            eddies.centres, eddies.radius, eddies.omega * eddies.strength, eddies.fixed.astype(np.float64),
        ]).reshape(-1, 5))

    def arrays(self, sim) -> dict[str, np.ndarray]:
        out = {"t": np.array(self.t, dtype=np.float64)}
        out.update({k: np.concatenate(v) for k, v in self.frames.items()})
        out["params"] = np.array(json.dumps(sim.resolved_params(), sort_keys=True))
        out["obstacles"] = np.array(json.dumps(sim.obstacle_records(), sort_keys=True))
        return out


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    fp = open(tmp, "xb")  # created here: never written through a link, or into a file left there
    try:
        with fp, zipfile.ZipFile(fp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, array in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(array), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=FIXED_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
        tmp.replace(path)  # a run that fails half way never leaves a truncated file under the name
    except BaseException:
        tmp.unlink(missing_ok=True)  # nor a .part beside it (a full disk, an interrupt)
        raise
