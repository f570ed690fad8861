"""Sweeps: many independent runs of the simulator, in parallel, each cached (MODEL.md §4, "Sweeps
beyond one machine").

A point is a plain, picklable config: a measure's name (a function of `measures`, looked up by
name in the worker) and its keyword arguments (scene name, `--set` overrides, seed, ...). It returns
plain numbers. The runner takes any `concurrent.futures.Executor`: a local process pool by
default, or `dask.distributed.Client(address).get_executor()` for a cluster. Each result is cached
under a hash of the point and of the code version, so a re-run computes only the new points.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import flowsim_core
from flowsim_core import assets_root


@dataclass(frozen=True)
class Point:
    """One run: `measure` names a function `module:function` that takes `args` and returns a dict of
    plain numbers; `labels` are carried to the result untouched (series, sweep axis values)."""

    measure: str
    args: dict
    labels: dict = field(default_factory=dict)

    def key(self, version: str) -> str:
        text = json.dumps({"measure": self.measure, "args": self.args, "code": version}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:24]


def code_version() -> str:
    """A hash of every source file and asset the results depend on: the simulator's modules, the
    scenes, meshes and reference data, and the measures themselves (this package)."""
    digest = hashlib.sha256()
    roots = [Path(flowsim_core.__file__).parent, assets_root(), Path(__file__).parent]
    for root in roots:
        for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in {".py", ".toml", ".stl", ".obj", ".csv"}):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def evaluate(point: Point) -> dict:
    """Run one point (in a worker): import its measure by name and call it. A point that raises is
    a result too (`error`: one line), so one bad point never ends a sweep."""
    module, name = point.measure.split(":")
    fn = getattr(importlib.import_module(module), name)
    try:
        return fn(**point.args)
    except Exception as exc:  # noqa: BLE001 - any failure of a run is reported in its row
        return {"error": f"{type(exc).__name__}: {exc}".splitlines()[0]}


@contextmanager
def executor_for(scheduler: str | None, workers: int):
    """A local process pool of `workers`, or the executor of the Dask cluster at `scheduler`;
    `workers` = 0: the points run one by one in this process (a thread of it)."""
    if workers == 0 and not scheduler:
        with ThreadPoolExecutor(max_workers=1) as pool:
            yield pool
        return
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler) as client:
            yield client.get_executor()
        return
    # spawn, not fork: a forked child of a process that has run numba's OpenMP threads aborts
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool


def run_points(points: Iterable[Point], executor: Executor, cache_dir: Path,
               progress: Callable[[int, int, Point, dict], None] | None = None) -> list[dict]:
    """Every point's result (labels, args and measures in one flat dict), from the cache where it
    has one, else computed on `executor`; in the order of `points`."""
    points = list(points)
    version = code_version()
    cache_dir.mkdir(parents=True, exist_ok=True)
    results: list[dict | None] = [None] * len(points)
    pending = {}
    for i, point in enumerate(points):
        path = cache_dir / f"{point.key(version)}.json"
        if path.exists():
            results[i] = json.loads(path.read_text())
        else:
            pending[executor.submit(evaluate, point)] = (i, path)
    done = len(points) - len(pending)
    for future in as_completed(pending):
        i, path = pending[future]
        point = points[i]
        row = {**point.labels, **_flat_args(point.args), **future.result()}
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(row))
        tmp.replace(path)  # atomic: a crash never leaves half a cache entry
        results[i] = row
        done += 1
        if progress is not None:
            progress(done, len(points), point, row)
    return results  # type: ignore[return-value]


def _flat_args(args: dict) -> dict:
    out = {}
    for key, value in args.items():
        if key == "overrides":
            out["overrides"] = " ".join(value)
        elif not isinstance(value, (list, dict, tuple)):
            out[key] = value
    return out

