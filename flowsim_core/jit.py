"""How every numba kernel in flowsim is compiled and threaded: one place for the options.

`cache=True` so that start-up and the tests reuse compiled kernels; `nogil=True` so that the
viewer's threads keep running while a kernel does (STYLE: kernels).

Where the compiled kernels are kept. numba checks a cached kernel against its own file only, yet a
kernel carries compiled into it every function it calls from other files (the 3D smoke's step
carries the ring field's lookup): edit ring_field.py and the smoke's cached step would go on with
the old lookup. So the cache is kept in a folder named by a hash of every flowsim source file's
name, size and modification time (KERNEL_CACHE): any change to any of them starts a cache of its
own, and the folders of other versions are removed once no process has started with them for an
hour. The folder is under NUMBA_CACHE_DIR if that is set, else beside this package (its __pycache__),
else in the user's cache folder. This module is the package's first import, so it is set before
any kernel is defined.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import time
from pathlib import Path

import numba

JIT = dict(cache=True, nogil=True)
STALE_S = 3600.0  # a cache folder of other sources unwritten for this long is removed


def source_stamp(roots: list[Path] | None = None) -> str:
    """A short hash of the name, size and modification time of every .py file under `roots`
    (default: this package's folder and, where it is installed, flowsim_app's)."""
    if roots is None:
        roots = [Path(__file__).parent]
        app = importlib.util.find_spec("flowsim_app")  # found, not imported
        if app is not None and app.submodule_search_locations:
            roots += [Path(p) for p in app.submodule_search_locations]
    digest = hashlib.sha1()
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            st = path.stat()
            digest.update(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return digest.hexdigest()[:16]


def kernel_cache() -> str | None:
    """The folder numba keeps flowsim's kernels in (module docstring); None: numba's own choice."""
    stamp = source_stamp()
    given = os.environ.get("NUMBA_CACHE_DIR")
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flowsim"
    for root in ([Path(given)] if given else [Path(__file__).parent / "__pycache__", user]):
        folder = root / f"flowsim-kernels-{stamp}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if not os.access(folder, os.W_OK):
                continue
            os.utime(folder)  # in use: a process of other sources leaves it for another STALE_S
        except OSError:
            continue
        for other in root.glob("flowsim-kernels-*"):
            try:
                if other != folder and time.time() - other.stat().st_mtime > STALE_S:
                    shutil.rmtree(other, ignore_errors=True)
            except OSError:
                pass
        return str(folder)
    return None


KERNEL_CACHE = kernel_cache()
if KERNEL_CACHE is not None:
    numba.config.CACHE_DIR = KERNEL_CACHE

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
