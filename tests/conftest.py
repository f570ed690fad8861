import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _strict_floats():
    # Any overflow, invalid operation or division by zero in a test is a bug, not noise.
    old = np.seterr(all="raise")
    yield
    np.seterr(**old)
