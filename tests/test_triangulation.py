from fractions import Fraction

import numpy as np
import pytest

from tissue_env.sim import MIN_CELLS, CellType, Tissue
from tissue_env.sim import triangulation as tg
from tissue_env.sim.predicates import incircle


def edges(t):
    tri, off = t.triangles()
    return tg.edge_set(tri, off, len(tri))


def fresh(t):
    return Tissue.from_positions(t.positions, t.box, t.cell_types, t.types)


def assert_topology(t):
    tri, off = t.triangles()
    n = t.n
    assert len(tri) == 2 * n
    e = edges(t)
    assert len(e) == 3 * n  # Euler on the torus: V - E + F = 0
    deg = np.bincount(np.array([[a, b] for a, b, _, _ in e]).ravel(), minlength=n)
    assert deg.min() >= 3 and deg.mean() == pytest.approx(6.0)
    adj = t._adj[: 2 * n]
    back = adj[adj // 3, adj % 3]
    np.testing.assert_array_equal(back, 3 * np.arange(2 * n)[:, None] + np.arange(3)[None, :])


def exact_incircle(a, b, c, d):
    F = [[Fraction(x) - Fraction(y) for x, y in zip(p, d)] for p in (a, b, c)]
    m = [[r[0], r[1], r[0] ** 2 + r[1] ** 2] for r in F]
    det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
           + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    return (det > 0) - (det < 0)


def test_incircle_exactly_cocircular_is_zero():
    assert incircle(0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0) == 0.0
    assert incircle(0.5, 0.5, 1.5, 0.5, 1.5, 1.5, 0.5, 1.5) == 0.0
    assert incircle(0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0 - 2.0 ** -40) > 0.0
    assert incircle(0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0 + 2.0 ** -40) < 0.0


def test_incircle_sign_agrees_with_exact_arithmetic_near_degenerate():
    rng = np.random.default_rng(1)
    wrong = 0
    decided = 0
    for _ in range(3000):
        cx, cy, r = rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(0.5, 3)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        pts = [(cx + r * np.cos(a), cy + r * np.sin(a)) for a in ang]  # nearly cocircular after rounding
        pts[3] = (pts[3][0] + rng.normal() * 1e-15, pts[3][1])
        a, b, c, d = pts[0], pts[1], pts[2], pts[3]
        got = incircle(*a, *b, *c, *d)
        ex = exact_incircle(a, b, c, d)
        if got != 0.0:
            decided += 1
            if np.sign(got) != ex:
                wrong += 1
    assert wrong == 0
    assert decided > 2500  # the double-double fallback resolves almost all of them


@pytest.mark.parametrize("n,seed", [(MIN_CELLS, 0), (MIN_CELLS, 1), (MIN_CELLS, 2), (40, 3), (1000, 4)])
def test_build_topology_invariants(n, seed):
    t = Tissue.random(n, seed=seed)
    assert_topology(t)


@pytest.mark.parametrize("p0", [3.8, 4.2])
def test_kept_triangulation_equals_rebuild_after_1e4_steps(p0):
    t = Tissue.random(256, types=[CellType(p0=p0, v0=0.1)], seed=11)
    t.step(10_000, 0.01)
    st = t.stats
    assert st["flips"] > 0
    assert_topology(t)
    assert edges(t) == edges(fresh(t))
    # fallback rebuilds are rare (counted), never the rule
    assert st["rebuilds"] <= 5


def test_insert_and_remove_are_local_and_exact():
    t = Tissue.random(300, types=[CellType(), CellType(a0=0.9)], fractions=[0.5, 0.5], seed=5)
    rng = np.random.default_rng(0)
    for k in range(200):
        if k % 3 == 2:
            t.remove_cell(int(rng.integers(t.n)))
        else:
            i = int(rng.integers(t.n))
            ang = rng.uniform(0, 2 * np.pi)
            idx = t.add_cell(i, 0.2 * np.array([np.cos(ang), np.sin(ang)]))
            assert idx == t.n - 1
    assert t.n == 300 + 134 - 66
    assert t.stats["rebuilds"] == 0
    assert_topology(t)
    assert edges(t) == edges(fresh(t))
    np.testing.assert_allclose(t.areas().sum(), np.prod(t.box), rtol=1e-12)


def test_remove_keeps_per_cell_data_aligned():
    t = Tissue.random(100, types=[CellType(), CellType(a0=0.9)], fractions=[0.5, 0.5], seed=6)
    pos, ct, ang = t.positions, t.cell_types, t.angles
    t.remove_cell(10)
    np.testing.assert_array_equal(t.positions[10], pos[99])
    assert t.cell_types[10] == ct[99] and t.angles[10] == ang[99]
    np.testing.assert_array_equal(t.positions[:10], pos[:10])


def test_square_lattice_works():
    """Every quad is exactly cocircular: the build breaks ties consistently,
    the kept triangulation never flips back and forth, the cells are unit
    squares.  At p0 = 4 (no tension) the lattice is force-free; at p0 = 3.8
    the perimeter is not differentiable there and the force is the one-sided
    derivative for the kept diagonals (finite, bounded by the tension)."""
    g = np.arange(10) + 0.5
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    t = Tissue.from_positions(xy, box=10.0, types=[CellType(p0=4.0, v0=0.0)])
    np.testing.assert_allclose(t.areas(), 1.0, atol=1e-12)
    np.testing.assert_allclose(t.perimeters(), 4.0, atol=1e-12)
    assert np.abs(t.forces()).max() < 1e-12
    flips = t.stats["flips"]
    t.step(50, 0.01)
    assert t.stats["flips"] == flips and t.stats["rebuilds"] == 0
    np.testing.assert_array_equal(t.positions, xy)
    s = Tissue.from_positions(xy, box=10.0, types=[CellType(p0=3.8, v0=0.0)])
    f = s.forces()
    assert np.all(np.isfinite(f)) and np.abs(f).max() <= 4 * 0.2 * 2 + 1e-12
    s.step(200, 0.01)
    assert_topology(s)
    np.testing.assert_allclose(s.areas().sum(), 100.0, rtol=1e-12)


def test_nearly_square_lattice_works():
    g = np.arange(10) + 0.5
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    xy = xy + np.random.default_rng(0).normal(0, 1e-13, xy.shape)
    t = Tissue.from_positions(xy, box=10.0, types=[CellType(p0=3.8)])
    assert_topology(t)
    t.step(100, 0.01)
    assert_topology(t)
    assert edges(t) == edges(fresh(t))


def test_near_coincident_points_are_refused():
    xy = np.random.default_rng(0).uniform(0, 10, (100, 2))
    xy[5] = xy[6] + 1e-12
    with pytest.raises(ValueError, match="separation"):
        Tissue.from_positions(xy, box=10.0)


def test_collinear_points_are_refused():
    xy = np.stack([np.linspace(0, 9.5, 50), np.full(50, 3.0)], 1)
    with pytest.raises(ValueError, match="triangulation"):
        Tissue.from_positions(xy, box=10.0)
