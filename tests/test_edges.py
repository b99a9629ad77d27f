"""Configurations at the edges (issue 24, points 3 and 5): reward weights whose rewards would overflow, numbers
beyond float range, numpy scalars, the horizon and the episode limit, the corner check's cost, f0 at its ends."""
import itertools
import math
import time

import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401  (registers the ids)
from tissue_env.envs import (
    PK,
    Biopsy,
    RewardWeights,
    Shift,
    Therapy,
    TherapyConfig,
    Toxicity,
    Variant,
    Variation,
    preset,
)
from tissue_env.envs.clinic import MAX_WEIGHT
from tissue_env.envs.config import MAX_HORIZON, THERAPY_PARAMS
from tissue_env.envs.therapy_env import TherapyEnv

QUICK = dict(n0=40, control_interval=0.05, warmup=0.5)


# ------------------------------------------------------------------------------------------ point 3: rewards
@pytest.mark.parametrize("kw, field", [(dict(failure=1e308, fraction=0, dose=1), "failure"),
                                       (dict(fraction=1e307), "fraction"), (dict(dose=1e308), "dose"),
                                       (dict(extinction=1e300), "extinction"),
                                       (dict(resident_loss=2e6), "resident_loss"),
                                       (dict(solidity=10 ** 400), "solidity")])
def test_reward_weights_that_would_overflow_are_refused_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"RewardWeights\.{field} = .* allowed: a finite number in \[0, 1e\+06\]"):
        RewardWeights(**kw)
    with pytest.raises(ValueError, match=r"Therapy\(t\)\.cost = 1e\+300 is invalid; allowed: .*\[0, 1e\+06\]"):
        Therapy("t", {"a0": 0.1}, cost=1e300)


def test_the_largest_weights_accepted_still_pay_a_finite_failure_charge():
    """Progression at once (f0 just below ``progression``), every weight and cost at its bound, the longest
    horizon: the failure is charged for ~1e6 remaining steps, and the reward is large but finite."""
    w = RewardWeights(fraction=MAX_WEIGHT, dose=MAX_WEIGHT, resident_loss=MAX_WEIGHT, solidity=MAX_WEIGHT,
                      extinction=MAX_WEIGHT, failure=MAX_WEIGHT)
    th = tuple(Therapy(f"t{i}", {"a0": 0.05}, cost=MAX_WEIGHT) for i in range(8))
    for reward in (w, RewardWeights(fraction=MAX_WEIGHT, dose=MAX_WEIGHT, resident_loss=MAX_WEIGHT,
                                    solidity=MAX_WEIGHT)):  # failure=None: the worst step, charged per step left
        env = TherapyEnv(preset(reward=reward, therapies=th, horizon=MAX_HORIZON, progression=0.21, f0=0.2,
                                **QUICK))
        env.reset(seed=0)
        for _ in range(300):
            _, r, term, trunc, info = env.step(np.zeros(8, np.float32))   # untreated: the mutant invades
            assert math.isfinite(r)
            if term or trunc:
                break
        assert info["reason"] == "progression" and -1e20 < r < -1e11   # charged for the steps left: finite
    with pytest.raises(ValueError, match=r"TherapyConfig\.horizon = 1000001 .* allowed: an integer in \[1, 1000000\]"):
        preset(horizon=MAX_HORIZON + 1)


# ---------------------------------------------------------------------------------- point 5: numbers and sizes
@pytest.mark.parametrize("make, field", [
    (lambda: PK(tau=10 ** 400), r"PK\.tau"), (lambda: PK(ec50=-10 ** 400), r"PK\.ec50"),
    (lambda: Toxicity(limit=10 ** 5000), r"Toxicity\.limit"),  # past Python's 4300-digit str() limit too
    (lambda: preset(f0=10 ** 400), r"TherapyConfig\.f0"),
    (lambda: preset(horizon=10 ** 400), r"TherapyConfig\.horizon"),
    (lambda: preset(n0=-10 ** 400), r"TherapyConfig\.n0"), (lambda: preset(n_bounds=(0.25, 10 ** 400)),
                                                            r"TherapyConfig\.n_bounds\[1\]"),
    (lambda: Variation(spread=10 ** 400), r"Variation\.spread"),
    (lambda: Shift("a0", 10 ** 400), r"Shift\(a0\)\.max_shift")])
def test_ints_beyond_float_range_are_refused_with_a_value_error_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field + r" = -?<an integer of about \d+ digits> is invalid; allowed"):
        make()


def test_numpy_scalars_are_accepted_as_the_numbers_they_hold():
    assert PK(tau=np.float32(4.0)) == PK(tau=4.0) and type(PK(tau=np.float32(4.0)).tau) is float
    assert Biopsy(every=np.int64(3)).every == 3 and type(Biopsy(every=np.int64(3)).every) is int
    cfg = preset(horizon=np.int64(30), n0=np.int32(64), f0=np.float64(0.25), dt=np.float64(0.02),
                 n_bounds=(np.float32(0.25), np.int8(4)), privileged=np.bool_(False), **{"warmup": np.float16(0.5)})
    ref = preset(horizon=30, n0=64, f0=0.25, dt=0.02, n_bounds=(0.25, 4), privileged=False,
                 warmup=0.5)
    assert cfg == ref and all(type(getattr(cfg, f)) is type(getattr(ref, f)) for f in ("horizon", "n0", "f0", "dt"))
    assert all(type(x) in (int, float) for x in cfg.n_bounds)
    assert RewardWeights(dose=np.float32(0.5)) == RewardWeights(dose=0.5)
    th = Therapy("t", {"a0": np.float32(0.25)}, selectivity=np.float64(0.5), cost=np.int64(1))
    assert th == Therapy("t", {"a0": 0.25}, selectivity=0.5, cost=1)
    # the same episode as with Python numbers, bit for bit
    a, b = TherapyEnv(preset(pk=PK(tau=np.float32(4.0)), **QUICK)), TherapyEnv(preset(pk=PK(tau=4.0), **QUICK))
    oa, ob = a.reset(seed=3)[0], b.reset(seed=3)[0]
    for _ in range(3):
        ra, rb = a.step(np.full(2, 0.5, np.float32)), b.step(np.full(2, 0.5, np.float32))
        assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1]
    assert np.array_equal(oa, ob)
    for bad, field in ((np.bool_(True), "PK.tau"), (np.complex64(1), "PK.tau"), ("4", "PK.tau")):
        with pytest.raises(ValueError, match=rf"{field} = .* allowed: a real number"):
            PK(tau=bad)
    with pytest.raises(ValueError, match=r"TherapyConfig\.horizon = 30\.0 is invalid; allowed: an integer"):
        preset(horizon=np.float64(30.0))


def test_f0_at_its_ends_is_refused_naming_f0():
    with pytest.raises(ValueError, match=r"TherapyConfig\.f0 = 0\.99 with f_max = 0\.95 .* allowed: f0 < f_max"):
        preset(f0=0.99)
    with pytest.raises(ValueError, match=r"TherapyConfig\.f0 = 0\.8 with progression = 0\.75 .* f0 < progression"):
        preset(f0=0.8, progression=0.75)
    with pytest.raises(ValueError, match=r"TherapyConfig\.f0 = 0\.999 with n0 = 100: .* no resident; allowed: "
                                         r"round\(f0 \* n0\) <= n0 - 1"):
        preset(f0=0.999, f_max=1.0)
    env = TherapyEnv(preset(f0=0.99, f_max=1.0, **dict(QUICK, n0=100)))   # 99 mutants, one resident
    assert env.reset(seed=0)[1]["f"] < 1.0


@pytest.mark.parametrize("how", ["make", "make_vec"])
def test_the_episode_limit_follows_the_configured_horizon(how):
    """A horizon above the preset's (200) runs to its end with reason "horizon", not cut at 200 as "running"."""
    kw = dict(QUICK, control_interval=0.01, horizon=205, f_max=1.0)
    if how == "make":
        env = gym.make("tissue_env/Therapy-v0", **kw)
        env.reset(seed=0)
        for n in range(1, 206):  # noqa: B007  (n: the steps it ran)
            *_, term, trunc, info = env.step(np.zeros(2, np.float32))
            if term or trunc:
                break
        assert (n, trunc, info["reason"]) == (205, True, "horizon")
        env = gym.make("tissue_env/Therapy-v0", **dict(kw, horizon=3))
        env.reset(seed=0)
        assert [env.step(np.zeros(2, np.float32))[4]["reason"] for _ in range(3)] == ["running"] * 2 + ["horizon"]
    else:
        venv = gym.make_vec("tissue_env/Therapy-v0", num_envs=2, **kw)
        try:
            venv.reset(seed=0)
            for n in range(1, 206):  # noqa: B007
                _, _, term, trunc, info = venv.step(np.zeros((2, 2), np.float32))
                if (term | trunc).any():
                    break
            assert n == 205 and trunc.all() and list(info["reason"]) == ["horizon"] * 2
        finally:
            venv.close()


def _brute_force_extremes(cfg):
    """Each type's parameter ranges over every corner of the box (what the check enumerated before)."""
    var = cfg.variation
    facs = [dict(zip(var.params, c)) for c in itertools.product(*[(1 - var.spread, 1 + var.spread)] * len(var.params))]
    lo, hi = {}, {}
    for v in var.variants:
        for ends in itertools.product(*v.shifts.values()):
            for fac in facs:
                for eff in itertools.product((0.0, 1.0), repeat=len(cfg.therapies)):
                    for j, ct in enumerate(cfg.cell_types(eff, variant=v.name, variant_shifts=dict(zip(v.shifts, ends)),
                                                          factors=fac)):
                        for p in THERAPY_PARAMS:
                            x = getattr(ct, p)
                            lo[j, p] = min(lo.get((j, p), math.inf), x)
                            hi[j, p] = max(hi.get((j, p), -math.inf), x)
    return lo, hi


def test_the_corner_check_is_not_exponential_and_finds_the_same_extremes():
    var = Variation(variants=(Variant("v", {"a0": (-0.1, 0.1), "p0": (0.0, 0.2)}),), spread=0.2,
                    params=("a0", "p0", "K", "gamma"))
    th = (Therapy("a", {"a0": 0.3}, selectivity=0.5), Therapy("b", (Shift("p0", -0.4, "scale"), Shift("a0", -0.2))),
          Therapy("c", {"K": 0.5}, acts_on="resident", selectivity=0.3), Therapy("d", {"gamma": -0.3}))
    t0 = time.perf_counter()
    cfg = preset(therapies=th, variation=var)   # 17.8 s before (2^10 corners); now a few dozen
    assert time.perf_counter() - t0 < 2.0
    lo, hi = _brute_force_extremes(cfg)
    mine = [cfg.cell_types(eff, variant=v, variant_shifts=s, factors=f) for v, s, f, eff, _ in cfg._extreme_corners()]
    for (j, p), x in lo.items():
        assert min(getattr(ts[j], p) for ts in mine) == pytest.approx(x, abs=1e-12)
        assert max(getattr(ts[j], p) for ts in mine) == pytest.approx(hi[j, p], abs=1e-12)
    big = tuple(Therapy(f"t{i}", {"a0": 0.05, "p0": -0.05}) for i in range(8))
    t0 = time.perf_counter()
    preset(therapies=big, variation=Variation(variants=(Variant("v", {p: (0.0, 0.01) for p in ("a0", "p0", "K")}),),
                                              spread=0.1, params=THERAPY_PARAMS))
    assert time.perf_counter() - t0 < 2.0   # 2^(8 + 8 + 3) corners before


def test_a_bad_type_at_a_mixed_corner_is_still_found():
    """Therapy a lowers the mutant's p0, b raises it: only a alone (not both, not none) takes p0 below 0.  Found,
    and named with that corner."""
    th = (Therapy("a", {"p0": -1.7}), Therapy("b", {"p0": 1.0}))
    preset(therapies=th, mutant=TherapyConfig().mutant.replace(p0=1.8))
    with pytest.raises(ValueError, match=r"therapy effects \{'a': 1\.0, 'b': 0\.0\} give an invalid cell type: "
                                         r"CellType\.p0 = -0\.19\d* is out of range"):
        preset(therapies=th, mutant=TherapyConfig().mutant.replace(p0=1.5))
