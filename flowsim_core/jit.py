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
