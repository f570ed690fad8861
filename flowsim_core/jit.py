"""How every numba kernel in flowsim is compiled and threaded: one place for the options.

`cache=True` so that start-up and the tests reuse compiled kernels; `nogil=True` so that the
viewer's threads keep running while a kernel does (STYLE: kernels).
"""

from __future__ import annotations

import contextlib

import numba

JIT = dict(cache=True, nogil=True)

# Work units for a parallel pair loop: runs of whole cells with about equal particle counts, enough
# of them that the threads stay balanced when the particles bunch up.
N_CHUNKS = 64

# Below this many items a parallel kernel costs more in waking threads than it saves (and, with
# the cores busy, a wake-up can wait a whole time slice): such calls run on the calling thread.
SERIAL_BELOW = 4096
# A pass of a few operations a particle (a copy, a wall test, a box test, a cell index) is compiled
# without `parallel` at all: bound by memory, it gains little from a second thread, and where the
# other core is busy (the viewer's threads, a browser beside it) its wait for that thread is the
# pass's whole cost. Measured with both cores in use, 13k particles: the wall pass 6.9 ms in
# parallel against 0.07 ms on the calling thread, the cell sort 4.8 against 0.24 ms.


@contextlib.contextmanager
def serial_if_small(n: int):
    """Run the numba kernels called inside on one thread when n < SERIAL_BELOW."""
    if n >= SERIAL_BELOW:
        yield
        return
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(old)
