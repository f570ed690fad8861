"""The parallel arrays of a particle state, changed together: append, keep, reorder, sort by cell.

Every model's state (water, smoke, fire, the eddies) holds one row per particle in several arrays,
row k of each describing the same particle; the state class names them in its `ROWS` (a class
attribute, `ids` among them). These helpers change every one of those arrays at once, so that no
model can append to or drop from one array and forget another:

  append_rows    new particles at the end, with fresh ids in order of birth (state.next_id)
  keep_rows      a mask (or a leading slice) of the particles, in their order
  reorder_rows   every row array gathered by an index (the cell order)
  sort_by_cell   bin the particles (neighbours.CellGrid) and reorder the rows by cell

Counters that differ by model (water's `emitted`, smoke's ledger, the eddies' `births`) stay with
the model.
"""

from __future__ import annotations

import numba
import numpy as np

from .jit import JIT
from .neighbours import CellGrid


def append_rows(state, **new: np.ndarray) -> int:
    """Append n particles to every array in `state.ROWS`, in place; returns n.

    `new` gives each row array but `ids` (n rows each); the new particles get the ids
    next_id, ..., next_id + n - 1. Nothing changes when n = 0.
    """
    given, wanted = set(new), set(state.ROWS) - {"ids"}
    if given != wanted:
        raise ValueError(f"append_rows: expected the arrays {sorted(wanted)}, got {sorted(given)}")
    n = len(next(iter(new.values())))
    if any(len(rows) != n for rows in new.values()):
        raise ValueError(f"append_rows: arrays of different lengths {[len(r) for r in new.values()]}")
    if n == 0:
        return 0
    new["ids"] = np.arange(state.next_id, state.next_id + n, dtype=np.int64)
    for name in state.ROWS:
        setattr(state, name, np.ascontiguousarray(np.concatenate([getattr(state, name), new[name]])))
    state.next_id += n
    return n


def keep_rows(state, keep: np.ndarray | slice) -> None:
    """Keep the particles `keep` selects ((N,) bool, or a slice such as [:n]) in every row array."""
    if isinstance(keep, slice):
        for name in state.ROWS:
            setattr(state, name, np.ascontiguousarray(getattr(state, name)[keep]))
        return
    # a mask as row indices, gathered: numpy's masked copy of an (N, 3) array costs 6x as much
    reorder_rows(state, np.flatnonzero(keep))


def reorder_rows(state, order: np.ndarray) -> None:
    """Row k of every row array becomes row order[k] (order: (M,) int64, a permutation or rows to keep)."""
    for name in state.ROWS:
        setattr(state, name, gather(getattr(state, name), order))


def sort_by_cell(state, radius: float) -> CellGrid:
    """The bin phase: counting-sort the particles by cell (side >= radius) so that each one's
    neighbours lie close in memory; reorders every row array and returns the grid."""
    grid = CellGrid.build(state.positions, radius)
    reorder_rows(state, grid.order)
    return grid


# A gather is a copy, bound by memory, not arithmetic: below this many rows the second thread's
# wake-up costs more than it copies, and with the other core busy (the viewer's threads, a browser)
# a wake-up can wait a whole time slice. Measured with both cores in use: 13k rows of 3 floats
# 223 us in parallel against 71 us on the calling thread; 200k rows 8.0 against 1.6 ms.
GATHER_PARALLEL_FROM = 1 << 18


def gather(src: np.ndarray, order: np.ndarray) -> np.ndarray:
    """A new array out[k] = src[order[k]] (src 1D or 2D; order need not be a permutation); in
    parallel from GATHER_PARALLEL_FROM rows."""
    out = np.empty((len(order),) + src.shape[1:], dtype=src.dtype)
    if len(order) >= GATHER_PARALLEL_FROM:
        (_gather_1d if src.ndim == 1 else _gather_2d)(src, order, out)
    else:
        (_gather_1d_serial if src.ndim == 1 else _gather_2d_serial)(src, order, out)
    return out


def gather_reference(src: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Numpy reference of gather."""
    return src[order]


@numba.njit(parallel=True, **JIT)
def _gather_1d(src, order, out):
    for k in numba.prange(order.shape[0]):
        out[k] = src[order[k]]


@numba.njit(parallel=True, **JIT)
def _gather_2d(src, order, out):
    # element by element: `out[k] = src[j]` would make a row view per particle (measured: 4x slower)
    dim = src.shape[1]
    for k in numba.prange(order.shape[0]):
        j = order[k]
        out[k, 0] = src[j, 0]
        if dim > 1:
            out[k, 1] = src[j, 1]
        if dim > 2:
            out[k, 2] = src[j, 2]
        for d in range(3, dim):
            out[k, d] = src[j, d]


@numba.njit(**JIT)
def _gather_1d_serial(src, order, out):
    for k in range(order.shape[0]):
        out[k] = src[order[k]]


@numba.njit(**JIT)
def _gather_2d_serial(src, order, out):
    for k in range(order.shape[0]):
        j = order[k]
        for d in range(src.shape[1]):
            out[k, d] = src[j, d]
