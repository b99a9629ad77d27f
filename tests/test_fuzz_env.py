"""Fuzzing the environment's inputs: random configurations and actions give
a ValueError with a message, or a working env with finite observations;
never another exception type, NaN, or a hang past the work budget.

Bounded for CI; ``TISSUE_FUZZ=1`` (or ``pytest --fuzz`` where the conftest
offers it) raises the example counts for a longer run.
"""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tissue_env.envs import PK, Biopsy, Therapy, TherapyEnv, Toxicity, preset
from tissue_env.sim import CellType, SimulationError

LONG = os.environ.get("TISSUE_FUZZ") == "1"
CFG = settings(max_examples=600 if LONG else 100, deadline=None, derandomize=not LONG,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
ACT = settings(max_examples=2000 if LONG else 150, deadline=None, derandomize=not LONG,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

weird = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 30, 10 ** 30),
                  st.booleans(), st.none(), st.text(max_size=3), st.complex_numbers(max_magnitude=10),
                  st.just(Therapy("t", {"a0": 0.1})))
number = st.floats(-1e3, 1e3, allow_nan=False)


def cell_types():
    return st.builds(lambda a0, p0, K, g, v0: dict(a0=a0, p0=p0, K=K, gamma=g, v0=v0),
                     st.one_of(st.floats(0.05, 5.0), weird), st.one_of(st.floats(1.0, 6.0), weird),
                     st.one_of(st.floats(0.0, 20.0), weird), st.one_of(st.floats(0.0, 20.0), weird),
                     st.one_of(st.floats(0.0, 1.0), weird))


fields = st.fixed_dictionaries({}, optional={
    "n0": st.one_of(st.integers(-5, 300), weird), "f0": st.one_of(st.floats(0, 1), weird),
    "dt": st.one_of(st.floats(1e-6, 0.2), weird), "control_interval": st.one_of(st.floats(0.005, 5.0), weird),
    "horizon": st.one_of(st.integers(-3, 50), weird), "warmup": st.one_of(st.floats(0, 5), weird),
    "f_max": st.one_of(st.floats(0, 1.2), weird), "progression": st.one_of(st.floats(0, 1.2), weird),
    "mutation_rate": st.one_of(st.floats(0, 1.5), weird), "f_resistant": st.one_of(st.floats(0, 1.5), weird),
    "action": st.sampled_from(["box", "symmetric", "discrete", "x", 3]),
    "observation": st.sampled_from(["vector", "biopsy", "image", "dict", None]),
    "n_bounds": st.one_of(st.tuples(st.floats(0, 1.5), st.floats(0, 5)), weird),
    "pk": st.one_of(st.none(), st.builds(lambda t, e: ("pk", t, e), number, number)),
    "toxicity": st.one_of(st.none(), st.builds(lambda lim, t: ("tox", lim, t), number, number)),
    "biopsy": st.one_of(st.none(), st.builds(lambda c, e, d: ("bio", c, e, d), st.integers(-2, 300),
                                             st.integers(-1, 10), st.integers(-1, 5))),
    "mutant": cell_types(), "resistant": st.one_of(st.none(), cell_types()),
    "therapy": st.builds(lambda sh, sel, cost, tox: (sh, sel, cost, tox), st.one_of(number, weird),
                         st.one_of(st.floats(-0.5, 1.5), weird), st.one_of(st.floats(-1, 1), weird),
                         st.one_of(st.floats(-1, 1), weird)),
})


# mostly in range, edges included: most of these build, so the run path is exercised too
plausible = st.fixed_dictionaries({}, optional={
    "n0": st.integers(16, 150), "f0": st.floats(0.01, 0.9), "dt": st.sampled_from([0.005, 0.01, 0.02, 0.04, 0.1]),
    "horizon": st.integers(1, 20), "warmup": st.floats(0, 2), "mutation_rate": st.floats(0, 1),
    "action": st.sampled_from(["box", "symmetric", "discrete"]), "observation": st.sampled_from(["vector", "dict"]),
    "pk": st.one_of(st.none(), st.builds(lambda t, e: ("pk", t, e), st.floats(0.01, 100), st.floats(0.01, 100))),
    "toxicity": st.one_of(st.none(), st.builds(lambda lim, t: ("tox", lim, t), st.floats(0.01, 10),
                                               st.floats(0.01, 50))),
    "mutant": st.builds(lambda a0, p0, K, g, v0: dict(a0=a0, p0=p0, K=K, gamma=g, v0=v0), st.floats(0.2, 3.0),
                        st.floats(2.0, 5.5), st.floats(0.0, 30.0), st.floats(0.0, 30.0), st.floats(0.0, 2.0)),
    "resistant": st.one_of(st.none(), st.just(dict(a0=0.9))),
    "therapy": st.builds(lambda sh, sel, cost, tox: (sh, sel, cost, tox), st.floats(-1.0, 2.0), st.floats(0, 1),
                         st.floats(0, 1), st.floats(0, 0.5)),
})


def build(kw):
    """Turn a drawn dict into TherapyConfig fields (constructing the parts may itself raise ValueError)."""
    out = {}
    for k, v in kw.items():
        if k == "pk" and v is not None:
            out[k] = PK(tau=v[1], ec50=v[2])
        elif k == "toxicity" and v is not None:
            out[k] = Toxicity(limit=v[1], tau=v[2])
        elif k == "biopsy" and v is not None:
            out[k] = Biopsy(cells=v[1], every=v[2], delay=v[3])
        elif k in ("mutant", "resistant") and v is not None:
            out[k] = CellType(**v)
        elif k == "therapy":
            sh, sel, cost, tox = v
            out["therapies"] = (Therapy("t", {"a0": sh}, selectivity=sel, cost=cost, toxicity=tox),)
            if not kw.get("toxicity") and isinstance(tox, float) and tox > 0:
                out.setdefault("toxicity", Toxicity())
        else:
            out[k] = v
    return out


@CFG
@given(st.one_of(fields, plausible))
def test_random_configs_are_refused_clearly_or_run(kw):
    try:
        cfg = preset(**build(kw))
    except ValueError as e:
        assert "allowed" in str(e) or "invalid" in str(e), str(e)   # names what is wrong and what would do
        return
    env = TherapyEnv(cfg)
    try:
        obs, _ = env.reset(seed=0)
    except SimulationError as e:            # a configuration that validates but cannot be relaxed says so
        assert "reset(seed=0)" in str(e)
        return
    for _ in range(2):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        vec = obs["vector"] if isinstance(obs, dict) else obs
        assert np.all(np.isfinite(vec)) and math.isfinite(r)
        if term or trunc:
            break


@pytest.fixture(scope="module")
def envs():
    out = {}
    for mode in ("box", "symmetric", "discrete"):
        e = TherapyEnv(preset(n0=40, horizon=10 ** 6, f_max=1.0, warmup=0.5, control_interval=0.05, action=mode))
        e.reset(seed=0)
        out[mode] = e
    return out


actions = st.one_of(
    st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5)), min_size=0, max_size=4),
    weird, st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.builds(lambda a, b: np.array([a, b]), st.floats(-2, 2), st.floats(-2, 2)),
    st.builds(lambda a: np.array([a, a], dtype=np.complex128), st.floats(-1, 1)),
    st.integers(-3, 12))


@ACT
@given(st.sampled_from(["box", "symmetric", "discrete"]), actions)
def test_random_actions_are_refused_clearly_before_anything_moves_or_accepted(envs, mode, action):
    env = envs[mode]
    t0 = env.core.tissue.time_steps
    try:
        doses = env.codec.doses(action)
    except ValueError as e:
        assert "allowed" in str(e) or "invalid" in str(e)
        with pytest.raises(ValueError):
            env.step(action)
        assert env.core.tissue.time_steps == t0
        return
    assert doses.shape == (2,) and np.all((0 <= doses) & (doses <= 1))
    obs, r, *_ = env.step(action)
    assert np.all(np.isfinite(obs)) and math.isfinite(r)
