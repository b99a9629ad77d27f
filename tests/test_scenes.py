import numpy as np
import pytest

from tissue_env.sim import observables as obs
from tissue_env.sim import scenes


def test_presets_and_convention():
    r = scenes.resident("liquid")
    assert (r.p0, r.K, r.gamma, r.v0, r.Dr, r.lam, r.r0) == (4.0, 1.0, 1.0, 0.05, 1.0, 1.0, 0.0)
    assert scenes.resident("fig5").p0 == 3.63 and scenes.resident("solid").p0 == 3.3
    t = scenes.HomogeneousGrowth(n0=64, convention="cellgpu").build(seed=0)
    assert t.types[0].K == 2.0 and t.types[0].gamma == 2.0
    with pytest.raises(ValueError, match="convention"):
        scenes.HomogeneousGrowth(convention="cellGPU")
    with pytest.raises(ValueError, match="phase"):
        scenes.resident("gas")
    with pytest.raises(ValueError, match="n0"):
        scenes.Invasion(n0=4)
    with pytest.raises(ValueError, match="f0"):
        scenes.Invasion(f0=1.5)


def test_scenes_build_only_what_they_need():
    mix = scenes.NoGrowthMixture(n0=100).build(seed=1)
    assert mix.growth is None and np.bincount(mix.cell_types).tolist() == [50, 50]
    hom = scenes.HomogeneousGrowth(n0=100).build(seed=1)
    assert len(hom.types) == 1 and hom.growth is not None


def test_droplet_invasion_is_compact_and_exact():
    sc = scenes.Invasion(n0=400, f0=0.1)
    t = sc.build(seed=2)
    ct = t.cell_types
    assert ct.sum() == 40
    d = t.positions - t.box / 2
    r = np.hypot(*d.T)
    assert r[ct == 1].max() < r[ct == 0].min() + 1e-12
    assert obs.mutant_fraction(t) == pytest.approx(0.1)
    s = scenes.Invasion(n0=400, f0=0.1, geometry="scattered").build(seed=2)
    assert s.cell_types.sum() == 40


def test_logit_slope_recovers_a_known_selection_coefficient():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 50, 26)
    s_true = -0.03
    F = []
    for _ in range(10):
        x = np.log(0.1 / 0.9) + s_true * t + rng.normal(0, 0.05, t.size)
        F.append(1 / (1 + np.exp(-x)))
    s, hw, slopes = obs.selection_from_logit(t, F)
    assert abs(s - s_true) < hw and hw < 0.005


def test_mixture_and_mean_field_formulas():
    s, se = obs.mixture_selection([0.95, 0.96, 0.94], [1.01, 1.0, 1.02], 0.9, 1.0, 1.0)
    assert s == pytest.approx(1.0 * ((0.95 - 1.01) - (0.9 - 1.0)), abs=1e-12) and se > 0
    c = obs.hexagon_c()
    assert c == pytest.approx(3.7224 / 2, abs=1e-4)
    # a smaller preferred area (d_a0 < 0) is an advantage; a higher p0 too (s_P > 0 for d_p0 > 0)
    assert obs.mean_field_s(1.0, 1.0, c, d_a0=-0.1) > 0
    assert obs.mean_field_s(1.0, 1.0, c, d_p0=0.1) > 0
    a = np.linspace(0.8, 1.2, 20)
    assert obs.fit_c(a, 2 * a + 1) == pytest.approx(2.0)


def test_invasion_run_ends_cleanly_on_extinction_and_records_per_type_means():
    res = scenes.resident("solid")
    sc = scenes.Invasion(n0=64, resident=res, mutant=res.replace(p0=2.6), f0=0.05)  # 3 cells, strongly deleterious
    rec = scenes.run_invasion(sc.build(seed=0), t_end=400, every=1.0)
    assert rec["end"] == "extinct" and rec["f"][-1] == 0.0 and rec["t"][-1] < 400
    assert np.isnan(rec["area_m"][-1]) and np.isfinite(rec["area_r"]).all()
    assert len(rec["t"]) == len(rec["f"]) == len(rec["n"])
    # the record's t counts control time, not integration substeps
    assert np.allclose(np.diff(rec["t"]), 1.0)


def test_invasion_run_saves_the_state_when_the_tissue_leaves_its_bounds(tmp_path):
    from tissue_env.sim import Growth, Tissue

    res = scenes.resident("solid", lam=0.0, r0=0.5)  # pure demographic noise, fast: hits max_cells
    sc = scenes.Invasion(n0=64, resident=res, mutant=res, f0=0.5, growth=Growth(max_cells=70))
    rec = scenes.run_invasion(sc.build(seed=3), t_end=200, failed_state=tmp_path / "failed.npz")
    assert rec["end"] == "error" and "above max_cells = 70" in rec["error"]
    t = Tissue.load(tmp_path / "failed.npz")  # the state at the stop, loadable and valid
    assert 60 <= t.n <= 71 and t.growth.max_cells == 70
    t.growth = None
    t.step(10, 0.01)


def test_rate_dt_guard_warns_or_substeps():
    from tissue_env.sim import Growth, RateWarning, Tissue

    ct = scenes.resident("solid", lam=0.0, r0=8.0)  # (rb + rd) dt = 16 * 0.01 = 0.16 > 0.1
    t = Tissue.random(64, types=[ct], seed=0)
    t.growth = Growth(max_cells=10_000)
    with pytest.warns(RateWarning, match=r"rate \* dt = 16 \* 0.01 = 0.16 at cell"):
        t.step(1, 0.01)
    before = t.time_steps
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t.step(1, 0.01, substep=True)  # split into 2 steps of 0.005: no warning
    assert t.time_steps - before == 2
    rb, rd = t.rates()
    assert np.allclose(rb, 8.0) and np.allclose(rd, 8.0)


def test_changing_types_takes_effect_and_is_validated():
    t = scenes.NoGrowthMixture(n0=64).build(seed=0)
    e0 = t.energy()
    r, m = t.types
    with pytest.raises(ValueError, match="exactly 2"):
        t.types = (r,)
    t.types = (r, m.replace(a0=1.5))
    assert t.types[1].a0 == 1.5 and t.energy() != e0
