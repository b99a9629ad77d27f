import numpy as np
import pytest

from tissue_env.sim import CellType, SimulationError, Tissue


def test_energy_non_increasing_without_activity():
    t = Tissue.random(256, types=[CellType(p0=3.8, v0=0.0), CellType(a0=0.9, p0=3.6, K=2.0, v0=0.0)],
                      fractions=[0.5, 0.5], seed=2)
    e = [t.energy()]
    for _ in range(1000):
        t.step(1, 0.01)
        e.append(t.energy())
    e = np.array(e)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert e[-1] < 0.5 * e[0]


def test_abp_mean_squared_displacement():
    v0, Dr, dt = 1.0, 1.0, 0.01
    t = Tissue.random(2000, types=[CellType(K=0.0, gamma=0.0, v0=v0, Dr=Dr)], seed=4)
    L = t.box
    prev = t.positions
    disp = np.zeros_like(prev)
    lags, msd = [], []
    for k in range(1, 301):
        t.step(2, dt)
        cur = t.positions
        d = cur - prev
        d -= L * np.round(d / L)
        disp += d
        prev = cur
        if k % 50 == 0:
            lags.append(2 * k * dt)
            msd.append(np.mean(np.sum(disp ** 2, 1)))
    lags = np.array(lags)
    theory = 2 * v0 ** 2 / Dr * (lags - (1 - np.exp(-Dr * lags)) / Dr)
    np.testing.assert_allclose(msd, theory, rtol=0.08)


def test_seeded_runs_are_bitwise_reproducible(hetero):
    a = hetero(300, seed=9)
    b = hetero(300, seed=9)
    a.step(300, 0.01)
    b.step(100, 0.01).step(200, 0.01)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.angles, b.angles)
    c = hetero(300, seed=10)
    c.step(300, 0.01)
    assert not np.array_equal(a.positions, c.positions)


def test_save_load_round_trip_then_step(hetero, tmp_path):
    a = hetero(250, seed=1)
    a.step(123, 0.01)
    a.save(tmp_path / "t.npz")
    b = type(a).load(tmp_path / "t.npz")
    assert b.n == a.n and b.types == a.types and b.time_steps == a.time_steps
    np.testing.assert_array_equal(a.positions, b.positions)
    a.step(200, 0.01)
    b.step(200, 0.01)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.angles, b.angles)
    np.testing.assert_array_equal(a.forces(), b.forces())


def test_copy_is_independent(hetero):
    a = hetero(100)
    b = a.copy()
    b.step(50, 0.01)
    assert a.time_steps == 0 and b.time_steps == 50
    assert not np.array_equal(a.positions, b.positions)


def test_activity_too_large_for_dt_is_refused():
    t = Tissue.random(200, types=[CellType(v0=500.0)], seed=0)
    with pytest.raises(ValueError, match="v0 \\* dt"):
        t.step(10, 0.01)
    assert t.time_steps == 0
    t.step(3, 1e-4)


def test_blow_up_raises_and_restores_state():
    """Bypassing the guard (private _advance) at 1e5 x its dt: even 1024
    substeps cannot save the explicit step; the error names step, cell and
    bound, and the tissue is left as before the call."""
    t = Tissue.random(200, types=[CellType(K=1e4, v0=0.0)], seed=0)
    dt = 1e5 * t.max_stable_dt()
    before = (t.positions, t.angles, t.time_steps, t.stats["steps"])
    with pytest.raises(SimulationError) as ei:
        t._advance(10, dt)
    err = ei.value
    assert err.step == 0 and 0 <= err.cell < t.n and "spacing" in err.bound
    assert f"cell {err.cell}" in str(err)
    np.testing.assert_array_equal(t.positions, before[0])
    np.testing.assert_array_equal(t.angles, before[1])
    assert (t.time_steps, t.stats["steps"]) == before[2:]
    t.step(3, t.max_stable_dt())  # still usable


def test_step_size_guard_refuses_names_bound_and_substeps():
    stiff = [CellType(K=100.0, gamma=1.0, p0=3.8, v0=0.0)]
    t = Tissue.random(200, types=stiff, seed=1)
    dt_max = t.max_stable_dt()
    assert dt_max < 0.01
    with pytest.raises(ValueError, match="stability bound") as ei:
        t.step(5, 0.01)
    assert f"{dt_max:.4g}" in str(ei.value)
    assert t.time_steps == 0
    a = t.copy()
    a.step(5, 0.01, substep=True)
    k = int(np.ceil(0.01 / dt_max))
    assert a.time_steps == 5 * k
    b = t.copy()
    b.step(5 * k, 0.01 / k)
    np.testing.assert_array_equal(a.positions, b.positions)


def test_guard_bound_is_meaningful():
    """At the guard's dt a stiff tissue relaxes with plain Euler steps; at
    twice that dt plain Euler is already unstable (the energy after the same
    time stays far above the relaxed one)."""
    t = Tissue.random(200, types=[CellType(K=100.0, gamma=1.0, p0=3.8, v0=0.0)], seed=1)
    dt_max = t.max_stable_dt()
    ok = t.copy()
    ok.step(500, dt_max)
    assert np.isfinite(ok.energy()) and ok.energy() < t.energy()
    assert ok.stats["refined_steps"] == 0 and ok.stats["rebuilds"] == 0
    bad = t.copy()
    bad._advance(250, 2 * dt_max)  # bypasses the guard on purpose
    assert bad.energy() > 2 * ok.energy()


def test_stiff_mutant_sets_the_guard():
    soft = CellType(K=1.0, v0=0.0)
    stiff = CellType(K=200.0, v0=0.0)
    a = Tissue.random(300, types=[soft, stiff], fractions=[0.9, 0.1], seed=2)
    b = Tissue.random(300, types=[soft, soft], fractions=[0.9, 0.1], seed=2)
    assert a.max_stable_dt() < 0.2 * b.max_stable_dt()
    assert a.stiffness()[1] == 1


def test_bad_step_arguments():
    t = Tissue.random(50)
    for bad in (np.nan, -0.01, 0.0, np.inf):
        with pytest.raises(ValueError, match="dt"):
            t.step(1, bad)
    with pytest.raises(ValueError, match="n_steps"):
        t.step(-1, 0.01)
    with pytest.raises(ValueError, match="n_steps"):
        t.step(1.5, 0.01)
    assert t.time_steps == 0


def test_threaded_step_is_deterministic_and_matches_serial(hetero):
    import numba
    a = hetero(3000, seed=8)
    b = a.copy()
    c = a.copy()
    a.step(200, 0.01)
    b.threads = min(2, numba.config.NUMBA_NUM_THREADS)
    b.step(200, 0.01)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-9)
    c.threads = b.threads
    c.step(120, 0.01).step(80, 0.01)
    np.testing.assert_array_equal(b.positions, c.positions)
    with pytest.raises(ValueError, match="threads"):
        a.threads = 0


def test_counter_rng_normals_and_rotation():
    from tissue_env.sim.rng import normal_pair, sincos_small
    z = np.array([normal_pair(np.uint64(12345), 7, i) for i in range(100_000)]).ravel()
    assert abs(z.mean()) < 0.01 and abs(z.var() - 1) < 0.01
    assert abs(np.mean(z ** 4) - 3) < 0.06
    assert abs(np.corrcoef(z[0::2], z[1::2])[0, 1]) < 0.01
    assert np.array_equal(normal_pair(np.uint64(1), 2, 3), normal_pair(np.uint64(1), 2, 3))
    d = np.linspace(-1.5, 1.5, 2001)
    sc = np.array([sincos_small(x) for x in d])
    np.testing.assert_allclose(sc[:, 0], np.sin(d), rtol=0, atol=3e-16)
    np.testing.assert_allclose(sc[:, 1], np.cos(d), rtol=0, atol=3e-16)


def test_auto_threads_stay_single_for_small_tissues():
    t = Tissue.random(200, seed=0)
    t.threads = "auto"
    assert t._thread_count() == 1
    t.step(10, 0.01)
    u = Tissue.random(200, seed=0)
    u.step(10, 0.01)
    np.testing.assert_array_equal(t.positions, u.positions)


@pytest.mark.parametrize("threads,growth", [(1, False), (1, True), (2, False)])
def test_geometry_left_by_the_step_loop_is_the_geometry_of_its_positions(threads, growth):
    """A completed step call leaves the areas, perimeters and forces current (the driver marks them valid
    instead of recomputing them): they must equal what a fresh computation at the same state gives, bitwise."""
    from tissue_env.sim import Growth

    t = Tissue.random(120, types=[CellType(p0=3.85, v0=0.3), CellType(a0=1.1, p0=3.6, v0=0.3, r0=0.05)],
                      fractions=[0.7, 0.3], seed=11)
    t.threads = threads
    if growth:
        t.growth = Growth()
    t.step(37, 0.01)
    fresh = t.copy()        # rebuilt from the saved state: its geometry is computed anew
    for f in ("areas", "perimeters", "forces", "pressures", "type_summary"):
        assert np.array_equal(getattr(t, f)(), getattr(fresh, f)()), f
    assert t.max_stable_dt() == fresh.max_stable_dt()


def test_new_cell_types_on_a_current_geometry_give_the_forces_of_a_full_recomputation():
    """Setting the types (every env step whose doses change) recomputes only the coefficients and forces of a
    current geometry; they must equal a full recomputation at the same state, bitwise."""
    t = Tissue.random(120, types=[CellType(p0=3.85, v0=0.3), CellType(a0=1.1, p0=3.6, v0=0.3)],
                      fractions=[0.7, 0.3], seed=5)
    t.step(20, 0.01)
    before = t.forces()                        # the geometry is current here
    t.types = tuple(ct.replace(a0=ct.a0 * 1.2, p0=ct.p0 + 0.2, gamma=ct.gamma * 2) for ct in t.types)
    fresh = t.copy()
    after = t.forces()
    assert not np.array_equal(before, after)
    for f in ("forces", "pressures", "energy", "type_summary", "max_stable_dt"):
        assert np.array_equal(getattr(t, f)(), getattr(fresh, f)()), f
    assert t.stats["flips"] == fresh.stats["flips"]
