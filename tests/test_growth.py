import numpy as np
import pytest
from test_triangulation import assert_topology, edges, fresh

from tissue_env.sim import CellType, RateWarning, SimulationError, Tissue
from tissue_env.sim.growth import Growth


def test_growth_config_is_validated():
    with pytest.raises(ValueError, match="Growth.law"):
        Growth(law="density")
    with pytest.raises(ValueError, match="Growth.sampler"):
        Growth(sampler="tau")
    with pytest.raises(ValueError, match="division_distance"):
        Growth(division_distance=0.95)
    with pytest.raises(ValueError, match="P_h"):
        Growth(P_h=float("nan"))
    t = Tissue.random(50)
    with pytest.raises(ValueError, match="growth"):
        t.growth = "area"


@pytest.mark.parametrize("sampler", ["exact", "bernoulli"])
def test_division_and_death_keep_box_area_and_a_valid_triangulation(sampler):
    ct = CellType(lam=0.0, r0=0.5, v0=0.05)  # pure demographic noise, ~1.5 events per step
    t = Tissue.random(300, types=[ct, ct.replace(a0=0.9)], fractions=[0.5, 0.5], seed=3)
    t.growth = Growth(sampler=sampler)
    for _ in range(20):
        t.step(25, 0.01)
        np.testing.assert_allclose(t.areas().sum(), np.prod(t.box), rtol=1e-10)
    events = t.stats["births"] + t.stats["deaths"]
    assert events > 100
    assert_topology(t)
    assert edges(t) == edges(fresh(t))
    # local updates, not a rebuild per event: fallbacks stay rare
    assert t.stats["rebuilds"] <= events / 50


def test_daughters_are_inside_the_mother_cell():
    t = Tissue.random(200, seed=1)
    polys = t.polygons()
    pos = t.positions
    from matplotlib.path import Path
    rng = np.random.default_rng(0)
    g = Growth()
    for i in rng.choice(200, 30, replace=False):
        nn = min(np.linalg.norm(((pos[j] - pos[i] + t.box / 2) % t.box) - t.box / 2) for j in t.neighbors()[i])
        half = min(0.5 * g.division_distance * np.sqrt(t.areas()[i]), 0.45 * nn)
        for phi in (0.0, 1.0, 2.5, 4.0):
            d = half * np.array([np.cos(phi), np.sin(phi)])
            for q in (pos[i] + d, pos[i] - d):
                assert Path(polys[i]).contains_point(q)


def critical_bd_stats(sampler, reps, n0=100, r0=1.0, steps=200, dt=0.01):
    ns = []
    for seed in range(reps):
        t = Tissue.random(n0, types=[CellType(lam=0.0, r0=r0, v0=0.0)], seed=seed)
        t.growth = Growth(sampler=sampler)
        t.step(steps, dt)
        ns.append(t.n)
    return np.array(ns)


def test_samplers_agree_with_the_birth_death_process():
    """rb = rd = r0 (critical linear birth-death): E N(t) = N0, Var N(t) = 2 r0 t N0."""
    n0, r0, T = 100, 0.2, 5.0
    var_th = 2 * r0 * T * n0
    for sampler in ("exact", "bernoulli"):
        ns = critical_bd_stats(sampler, 60, n0=n0, r0=r0, steps=500)
        se_mean = np.sqrt(var_th / len(ns))
        assert abs(ns.mean() - n0) < 4 * se_mean, sampler
        # variance of the sample variance ~ 2 var^2 / (m - 1)
        assert abs(ns.var(ddof=1) - var_th) < 4 * np.sqrt(2 / (len(ns) - 1)) * var_th, sampler


def test_growth_is_reproducible_and_survives_save_load(tmp_path):
    def make():
        t = Tissue.random(150, types=[CellType(lam=1.0, r0=0.5, a0=0.9)], seed=4)
        t.growth = Growth()
        return t
    a, b = make(), make()
    a.step(300, 0.01)
    b.step(100, 0.01)
    b.save(tmp_path / "g.npz")
    b = Tissue.load(tmp_path / "g.npz")
    assert b.growth == a.growth
    b.step(200, 0.01)
    assert a.n == b.n
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.cell_types, b.cell_types)


def test_collapse_stops_with_a_clear_error():
    t = Tissue.random(30, types=[CellType(lam=0.0, r0=0.0)], seed=0)
    t.growth = Growth()
    # an all-death tissue: large a0 deficit means big death rates
    t2 = Tissue.random(30, types=[CellType(lam=50.0, a0=5.0, r0=0.0)], seed=0)
    t2.growth = Growth()
    with pytest.raises(SimulationError, match="below the minimum") as err, pytest.warns(RateWarning):
        t2.step(2000, 0.01)  # rate * dt = 2: warned, and then the tissue collapses
    assert t2.n >= 8 and err.value.kind == "too_few"
    t2.growth = None
    t2.step(10, min(0.01, t2.max_stable_dt()))  # the kept state is valid
    t.step(10, 0.01)
    assert t.n == 30


def test_max_cells_stops_growth():
    t = Tissue.random(50, types=[CellType(lam=0.0, r0=3.0)], seed=0)
    t.growth = Growth(max_cells=60, sampler="bernoulli")
    with pytest.raises(SimulationError, match="max_cells") as err:
        for _ in range(200):
            t.step(50, 0.01)
    assert err.value.kind == "too_many"


@pytest.mark.slow
def test_area_coupling_steady_state_is_n0_over_a0():
    t = Tissue.random(400, types=[CellType(lam=1.0, r0=0.0, a0=0.8, p0=3.8)], seed=2)
    t.growth = Growth(law="area")
    t.step(3000, 0.01)  # grow to the plateau
    ns = []
    for _ in range(40):
        t.step(100, 0.01)
        ns.append(t.n)
    assert np.mean(ns) == pytest.approx(1.25 * 400, rel=0.05)


@pytest.mark.slow
def test_pressure_coupling_holds_n0_with_the_homeostatic_pressure():
    from tissue_env.sim.growth import homeostatic_pressure
    ct = CellType(lam=1.0, r0=0.0, a0=0.8, p0=3.3)
    t = Tissue.random(300, types=[ct], seed=5)
    P_h = homeostatic_pressure(t, n_steps=1000)
    t.growth = Growth(law="pressure", P_h=P_h)
    ns = []
    for _ in range(40):
        t.step(100, 0.01)
        ns.append(t.n)
    assert np.mean(ns[10:]) == pytest.approx(300, rel=0.05)
