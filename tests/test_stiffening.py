"""Issue 33, point 3: a configuration TherapyConfig accepts runs every episode to a task outcome, within a
bounded cost per control step (docs/numerics.md, "Bounded cost of a control step").

Before: a pressure-law env with a stiff resident (gamma = 10 at dt = 0.01) raised ValueError at every reset
(its homeostatic pressure was measured with steps that did not split when the guard asked), and the
resistance patient (spread 0.3465, seed 7) ended "error" after control steps of up to 2.1 s (WorkBudgetError:
1,676 substeps per step against a budget of 1,000), as did 2 of 18 spreads in [0.25, 0.35] at that patient.
Now a tissue whose geometry stiffens past ``TherapyConfig.max_substeps`` (MAX_STIFFENING x the substeps a
relaxed tissue of the stiffest type needs) ends the episode as "collapse", charged as a failure."""
import numpy as np
import pytest

from tissue_env.envs import TherapyEnv, Variation, preset
from tissue_env.envs.config import MAX_STIFFENING, TherapyConfig
from tissue_env.sim import CellType, SimulationError
from tissue_env.sim.growth import homeostatic_pressure
from tissue_env.sim.guard import WorkBudgetError
from tissue_env.sim.scenes import HomogeneousGrowth

OUTCOMES = ("extinct", "fixed", "progression", "toxicity", "collapse", "horizon")


def _episode(env, seed):
    """One episode at zero dose: (final info, the largest substeps per mechanics step of a control step)."""
    env.reset(seed=seed)
    cfg = env.unwrapped.config
    a = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    k = 0
    while True:
        s0 = env.unwrapped.core.tissue.time_steps
        _obs, r, term, trunc, info = env.step(a)
        k = max(k, (env.unwrapped.core.tissue.time_steps - s0) / cfg.steps_per_control)
        assert np.isfinite(r)
        if term or trunc:
            return info, k, r


def test_a_stiff_resident_under_the_pressure_law_resets():
    cfg = TherapyConfig(growth_law="pressure", resident=CellType(p0=3.3, gamma=10.0))
    env = TherapyEnv(cfg)
    env.reset(seed=0)   # raised ValueError ("dt = 0.01 exceeds the stability bound ...; pass substep=True")
    info, k, _ = _episode(env, 0)
    assert info["reason"] in OUTCOMES and k <= cfg.max_substeps


def test_homeostatic_pressure_splits_steps_and_is_unchanged_where_none_needs_it():
    stiff = HomogeneousGrowth(n0=64, cell=CellType(p0=3.3, gamma=10.0)).build(seed=0)
    with pytest.raises(ValueError, match="stability bound"):
        homeostatic_pressure(stiff, n_steps=40, dt=0.01, substep=False)
    assert np.isfinite(homeostatic_pressure(stiff, n_steps=40, dt=0.01))
    soft = HomogeneousGrowth(n0=64, cell=CellType(p0=3.3)).build(seed=0)
    assert homeostatic_pressure(soft, n_steps=200, dt=0.01) == homeostatic_pressure(soft, n_steps=200, dt=0.01,
                                                                                       substep=False)


def _resistance(spread):
    b = preset("resistance")
    return TherapyEnv(preset("resistance", variation=Variation(variants=b.variation.variants, spread=spread)))


def test_the_resistance_patient_ends_in_a_task_outcome_within_the_bounded_cost():
    env = _resistance(0.3465)
    cfg = env.unwrapped.config
    assert cfg.guard_substeps == 1 and cfg.max_substeps == MAX_STIFFENING
    info, k, r = _episode(env, 7)
    assert info["reason"] == "collapse" and info["error"] == "", info   # was "error" (WorkBudgetError)
    assert k <= cfg.max_substeps
    assert "stiffened past the substep bound" in env.unwrapped.core.collapse_detail
    left = cfg.horizon - info["control_step"]
    assert r <= -cfg.failure_rate * left + 1e-9   # failure is never cheap: charged to the horizon


@pytest.mark.slow
def test_eighteen_spreads_at_the_resistance_patient_end_in_task_outcomes():
    ends = []
    for spread in np.linspace(0.25, 0.35, 18):
        env = _resistance(float(spread))
        info, k, _ = _episode(env, 7)
        assert info["reason"] in OUTCOMES, (spread, info["reason"], info["error"])
        assert k <= env.unwrapped.config.max_substeps
        ends.append(info["reason"])
    assert ends.count("progression") >= 9, ends   # most patients progress untreated, as the task says


@pytest.mark.parametrize("how", ["up_front", "within_the_call"])
def test_a_step_the_substep_bound_refuses_ends_as_collapse_charged_as_a_failure(monkeypatch, how):
    env = TherapyEnv(preset(horizon=8, warmup=0.5))
    env.reset(seed=0)
    tis = env.unwrapped.core.tissue
    before = tis.positions.copy()
    seen = {}

    def refuse(n_steps, dt, substep=False, max_substeps=None):
        seen["max_substeps"] = max_substeps
        if how == "up_front":
            raise WorkBudgetError("dt = 0.01 needs k = 1123 substeps per step ... above the work budget")
        raise SimulationError("step 200 of this call: the geometry stiffened: ...", step=200, kind="budget")

    monkeypatch.setattr(tis, "step", refuse)
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert seen["max_substeps"] == env.unwrapped.config.max_substeps
    assert term and not trunc and info["reason"] == "collapse" and info["error"] == ""
    assert np.all(np.isfinite(obs)) and np.array_equal(tis.positions, before)
    assert r <= -env.unwrapped.config.failure_rate * (env.unwrapped.config.horizon - 1) + 1e-9


def test_the_substep_bound_of_a_configuration():
    cfg = preset()
    assert cfg.guard_substeps == 1 and cfg.max_substeps == MAX_STIFFENING
    stiff = preset(resident=CellType(p0=3.3, gamma=10.0), mutant=CellType(p0=3.3, a0=0.8, gamma=10.0))
    assert stiff.guard_substeps >= 2 and stiff.max_substeps == MAX_STIFFENING * stiff.guard_substeps
    big = preset(n0=20_000, warmup=0.0)   # a control step of 80,000 cells x 100 steps: the work budget caps it
    assert big.max_substeps == 2e8 // (80_000 * 100)
