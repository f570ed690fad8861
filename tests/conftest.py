import os
from pathlib import Path

import numpy as np
import pytest


def pytest_configure(config):
    # Under pytest-xdist (README's `-n 2`) each worker compiles into a numba cache of its own:
    # numba's cache index is not safe against two processes adding different signatures of one
    # function at once (each rewrites the index it read, and one's entry can name the other's
    # code). Set in the environment before any test module imports flowsim_core, whose jit.py
    # keeps the kernels under it, so the command lines the tests start share their worker's cache.
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:
        base = os.environ.get("NUMBA_CACHE_DIR") or str(Path(config.rootpath) / ".numba-cache")
        os.environ["NUMBA_CACHE_DIR"] = str(Path(base) / worker)


@pytest.fixture(autouse=True, scope="session")
def _own_cache_dir(tmp_path_factory):
    # The settled water a Simulation keeps (flowsim_core.settle_cache) goes to this run's own folder,
    # never the user's cache; set in the environment, so the command lines the tests start use it too.
    old = os.environ.get("FLOWSIM_CACHE_DIR")
    os.environ["FLOWSIM_CACHE_DIR"] = str(tmp_path_factory.mktemp("flowsim-cache"))
    yield
    if old is None:
        os.environ.pop("FLOWSIM_CACHE_DIR", None)
    else:
        os.environ["FLOWSIM_CACHE_DIR"] = old


@pytest.fixture(autouse=True)
def _strict_floats():
    # Any overflow, invalid operation or division by zero in a test is a bug, not noise.
    old = np.seterr(all="raise")
    yield
    np.seterr(**old)
