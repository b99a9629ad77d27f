import numpy as np
import pytest

from tissue_env.sim import CellType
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
