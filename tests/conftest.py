import os

import numpy as np
import pytest

from tissue_env.sim import CellType, Tissue

RES = CellType(a0=1.0, p0=3.8, K=1.0, gamma=1.0, v0=0.05, Dr=1.0)
MUT = CellType(a0=0.9, p0=3.5, K=2.5, gamma=0.4, v0=0.1, Dr=0.5)


@pytest.fixture
def hetero():
    """A random two-type tissue with both K and gamma varied per type."""
    def make(n=200, seed=0, **kw):
        return Tissue.random(n=n, types=[RES, MUT], fractions=[0.6, 0.4], seed=seed, **kw)
    return make


def fd_forces(t, cells, h=1e-6):
    """Central finite difference of Tissue.energy() for the given cells."""
    base = t._pos[: t.n].copy()
    out = np.zeros((len(cells), 2))
    for r, i in enumerate(cells):
        for d in range(2):
            t._pos[i, d] = base[i, d] + h
            t._geom_ok = False
            ep = t.energy()
            t._pos[i, d] = base[i, d] - h
            t._geom_ok = False
            em = t.energy()
            t._pos[i, d] = base[i, d]
            t._geom_ok = False
            out[r, d] = -(ep - em) / (2 * h)
    return out


def pytest_addoption(parser):
    parser.addoption("--fuzz", action="store_true", default=False,
                     help="long fuzz run of tests/test_fuzz.py: random (not derandomized) examples, "
                          "TISSUE_FUZZ_EXAMPLES per test (default 2000); same as TISSUE_FUZZ=1")


def pytest_configure(config):
    if config.getoption("--fuzz"):
        os.environ["TISSUE_FUZZ"] = "1"  # read by tests/test_fuzz.py at import, after this hook
