import dataclasses
import math

import numpy as np
import pytest

from tissue_env.sim import MIN_CELLS, CellType, Tissue


@pytest.mark.parametrize("field,value", [
    ("K", -1.0), ("gamma", -0.1), ("Dr", -1.0), ("v0", -0.01), ("a0", 0.0), ("a0", -1.0), ("p0", 0.0),
    ("lam", -1.0), ("r0", -0.5), ("K", math.nan), ("p0", math.inf), ("beta", math.nan), ("K", "stiff"),
])
def test_celltype_rejects_out_of_range(field, value):
    with pytest.raises(ValueError) as ei:
        CellType(**{field: value})
    msg = str(ei.value)
    assert f"CellType.{field}" in msg and "allowed" in msg


def test_celltype_is_frozen_and_replace_validates():
    c = CellType(a0=0.9)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.a0 = 1.0
    assert c.replace(p0=4.0).p0 == 4.0 and c.replace(p0=4.0).a0 == 0.9
    with pytest.raises(ValueError, match="no parameter"):
        c.replace(stiffness=2.0)
    with pytest.raises(ValueError, match="CellType.K"):
        c.replace(K=-2.0)


def test_random_rejects_bad_fractions_and_sizes():
    with pytest.raises(ValueError, match="fractions"):
        Tissue.random(100, types=[CellType(), CellType()], fractions=[0.5, 0.6])
    with pytest.raises(ValueError, match="fractions"):
        Tissue.random(100, types=[CellType(), CellType()], fractions=[1.2, -0.2])
    with pytest.raises(ValueError, match="fractions"):
        Tissue.random(100, types=[CellType(), CellType()], fractions=[np.nan, 1.0])
    with pytest.raises(ValueError, match=f"n >= {MIN_CELLS}"):
        Tissue.random(MIN_CELLS - 1)
    with pytest.raises(ValueError, match="box"):
        Tissue.random(100, box=-3.0)


def test_from_positions_rejects_bad_input():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 10, (100, 2))
    with pytest.raises(ValueError, match=r"positions\[7\]"):
        bad = xy.copy()
        bad[7, 1] = np.nan
        Tissue.from_positions(bad, box=10.0)
    with pytest.raises(ValueError, match="cell_types"):
        Tissue.from_positions(xy, box=10.0, cell_types=np.full(100, 2), types=[CellType(), CellType()])
    with pytest.raises(ValueError, match="mu"):
        Tissue.from_positions(xy, box=10.0, mu=-1.0)


def test_exact_type_fractions():
    t = Tissue.random(400, types=[CellType(), CellType(a0=0.9)], fractions=[0.9, 0.1], seed=3)
    assert np.bincount(t.cell_types).tolist() == [360, 40]


def test_arrays_are_fresh_copies(hetero):
    t = hetero(100)
    p = t.positions
    p[:] = 0
    assert not np.all(t.positions == 0)
    a = t.angles
    a[:] = 7
    assert not np.all(t.angles == 7)
    ct = t.cell_types
    ct[:] = 1
    assert not np.all(t.cell_types == 1)
