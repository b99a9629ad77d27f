"""Mutation at division (Growth.mutation): the new daughter of a dividing
cell of one type becomes another type with a given probability."""
import math

import numpy as np
import pytest
from scipy import stats

from tissue_env.sim import CellType, Growth, Tissue
from tissue_env.sim.scenes import resident


def _tissue(mu, seed=3):
    sens = resident("solid", r0=0.3)                      # divides and dies (demographic noise + area coupling)
    res = resident("solid", r0=0.0, lam=0.0)              # never divides or dies: every one of them is a mutation
    t = Tissue.random(100, types=[sens, res], fractions=[0.999, 0.001], seed=seed)
    t.cell_types = np.zeros(t.n, dtype=np.int64)
    t.growth = Growth(sampler="exact", mutation=((0, 1, mu),))
    return t


def test_mutant_daughters_are_binomial_in_the_divisions():
    # pooled over independent tissues, the resistant daughters must follow Binomial(divisions, mu)
    mu = 0.05
    k = births = 0
    for seed in range(4):
        t = _tissue(mu, seed)
        t.step(2000, 0.01)
        births += t.stats["births"]
        n_res = int((t.cell_types == 1).sum())
        assert n_res == t.stats["mutations"]          # the counter counts exactly the cells that changed type
        k += n_res
    assert births > 500
    p = stats.binomtest(k, births, mu).pvalue
    assert p > 1e-3, (k, births, mu)


def test_mutation_is_reproducible_and_off_by_default():
    a, b = _tissue(0.2), _tissue(0.2)
    a.step(300, 0.01)
    b.step(300, 0.01)
    assert np.array_equal(a.cell_types, b.cell_types) and np.array_equal(a.positions, b.positions)
    assert a.stats["mutations"] > 0
    c = _tissue(0.0)
    d = _tissue(0.2)
    d.growth = Growth(sampler="exact")                    # no rule: the same trajectory as probability 0
    c.step(300, 0.01)
    d.step(300, 0.01)
    assert np.array_equal(c.positions, d.positions) and (c.cell_types == 0).all()


def test_mutation_probability_one_turns_every_new_daughter():
    t = _tissue(1.0)
    t.step(500, 0.01)
    assert t.stats["births"] > 0 and int((t.cell_types == 1).sum()) == t.stats["births"]


@pytest.mark.parametrize("rule, field", [
    (((0, 1, 1.5),), "probability"), (((0, 1, math.nan),), "probability"), (((0, 0, 0.1),), "from_type = to_type"),
    (((-1, 1, 0.1),), "from_type"), (((0, 1),), "triples"), (((0, 1, 0.1), (0, 2, 0.1)), "one per type"),
    (5, "triples"),
])
def test_bad_mutation_rules_are_refused(rule, field):
    with pytest.raises(ValueError, match=field):
        Growth(mutation=rule)


def test_mutation_to_a_missing_type_is_refused_when_set():
    t = Tissue.random(40, types=[CellType()], seed=0)
    with pytest.raises(ValueError, match="types 0..0"):
        t.growth = Growth(mutation=((0, 1, 0.1),))
    assert t.growth is None
