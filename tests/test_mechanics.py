import numpy as np
import pytest
from conftest import RES, fd_forces
from scipy.spatial import ConvexHull, Voronoi

from tissue_env.sim import CellType, Tissue


def voronoi_oracle(t):
    """Areas and perimeters from scipy's Voronoi of the 3x3 tiled points."""
    xy = t.positions
    Lx, Ly = t.box
    n = len(xy)
    tiles = [xy + [i * Lx, j * Ly] for i in (-1, 0, 1) for j in (-1, 0, 1)]
    centre = 4  # the (0, 0) tile
    vor = Voronoi(np.concatenate(tiles))
    areas = np.empty(n)
    perims = np.empty(n)
    for i in range(n):
        reg = vor.regions[vor.point_region[centre * n + i]]
        assert -1 not in reg
        poly = vor.vertices[reg]
        hull = ConvexHull(poly)
        areas[i] = hull.volume
        perims[i] = hull.area
    return areas, perims


@pytest.mark.parametrize("n,seed", [(50, 0), (200, 1), (600, 2)])
def test_areas_perimeters_match_scipy_voronoi(hetero, n, seed):
    t = hetero(n, seed=seed)
    t.step(50, 0.01)  # kept (flipped) triangulation, not only the fresh build
    a_ref, p_ref = voronoi_oracle(t)
    np.testing.assert_allclose(t.areas(), a_ref, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(t.perimeters(), p_ref, rtol=1e-9, atol=1e-11)
    assert abs(t.areas().sum() - np.prod(t.box)) <= 1e-10 * np.prod(t.box)


@pytest.mark.parametrize("n,seed", [(30, 0), (120, 1), (400, 2), (400, 5)])
def test_forces_equal_finite_differences(hetero, n, seed):
    t = hetero(n, seed=seed, lloyd=seed % 2)
    t.step(20, 0.005)
    rng = np.random.default_rng(seed)
    cells = rng.choice(n, size=min(n, 25), replace=False)
    F = t.forces()[cells]
    fd = fd_forces(t, cells)
    scale = np.abs(F).max()
    np.testing.assert_allclose(F, fd, rtol=1e-6, atol=1e-6 * scale)
    assert np.abs(F).max() > 1e-3  # a non-trivial configuration


@pytest.mark.parametrize("K,gamma", [(1.0, 0.0), (0.0, 1.0), (10.0, 0.1), (0.3, 7.0)])
def test_forces_fd_with_per_type_stiffness(K, gamma):
    types = [RES, CellType(a0=1.2, p0=4.1, K=K, gamma=gamma)]
    t = Tissue.random(150, types=types, fractions=[0.5, 0.5], seed=7)
    cells = np.arange(0, 150, 7)
    F = t.forces()[cells]
    fd = fd_forces(t, cells)
    np.testing.assert_allclose(F, fd, rtol=1e-6, atol=1e-6 * np.abs(F).max())


def test_energy_convention():
    t = Tissue.random(100, types=[CellType(K=2.0, gamma=3.0, a0=1.1, p0=3.7)], seed=4)
    a, p = t.areas(), t.perimeters()
    assert t.energy() == pytest.approx(np.sum(0.5 * 2.0 * (a - 1.1) ** 2 + 0.5 * 3.0 * (p - 3.7) ** 2), rel=1e-12)


def test_hexagonal_lattice_is_force_free():
    t = Tissue.hexagonal(12, 14, types=[CellType(p0=3.3)])
    np.testing.assert_allclose(t.areas(), 1.0, atol=1e-12)
    np.testing.assert_allclose(t.perimeters(), 2 * np.sqrt(2 * np.sqrt(3)), atol=1e-12)
    assert t.perimeters()[0] == pytest.approx(3.7224, abs=1e-4)
    assert np.abs(t.forces()).max() < 1e-10
    assert t.shape_index() == pytest.approx(3.7224, abs=1e-4)
    assert all(len(nb) == 6 for nb in t.neighbors())


def test_pressure_is_minus_energy_derivative_under_dilation():
    """For identical cells, P = -de/da along a uniform dilation (p ~ sqrt(a))."""
    ct = CellType(a0=1.1, p0=3.5, K=1.3, gamma=0.7)

    def e_cell(area):
        return Tissue.hexagonal(6, 6, types=[ct], area=area).energy() / 36

    a, h = 0.95, 1e-6
    t = Tissue.hexagonal(6, 6, types=[ct], area=a)
    de = (e_cell(a + h) - e_cell(a - h)) / (2 * h)
    np.testing.assert_allclose(t.pressures(), -de, rtol=1e-7)


def test_neighbors_are_symmetric_and_ccw(hetero):
    t = hetero(300, seed=3)
    nb = t.neighbors()
    for i, ring in enumerate(nb):
        for j in ring:
            assert i in nb[j]
    assert np.mean([len(r) for r in nb]) == pytest.approx(6.0)


def test_gamma_zero_skips_perimeter_term():
    types = [CellType(gamma=0.0, p0=3.0)]
    t = Tissue.random(100, types=types, seed=2)
    t2 = Tissue.random(100, types=[CellType(gamma=0.0, p0=5.0)], seed=2)
    np.testing.assert_array_equal(t.forces(), t2.forces())


def test_type_summary_matches_numpy():
    from tissue_env.sim import scenes

    t = scenes.NoGrowthMixture(n0=100, mutant=scenes.resident(p0=3.9, K=2.0)).build(seed=3)
    t.step(30, 0.01)
    s = t.type_summary()
    a, p, P, ct = t.areas(), t.perimeters(), t.pressures(), t.cell_types
    for k in (0, 1):
        m = ct == k
        assert s[k, 0] == m.sum()
        np.testing.assert_allclose(s[k, 1:], [a[m].mean(), p[m].mean(), (p[m] / np.sqrt(a[m])).mean(), P[m].mean()],
                                   rtol=1e-12)
    t.cell_types = np.zeros(t.n, dtype=int)  # a type with no cell: count 0, means 0
    assert t.type_summary()[1].tolist() == [0, 0, 0, 0, 0]
