import os

import numpy as np
import pytest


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
