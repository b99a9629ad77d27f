"""Fuzzing the environment's inputs: random configurations and actions give
a ValueError with a message, or a working env with finite observations;
never another exception type, NaN, or a hang past the work budget.

Bounded for CI; ``TISSUE_FUZZ=1`` (or ``pytest --fuzz`` where the conftest
offers it) raises the example counts for a longer run (``TISSUE_FUZZ_EXAMPLES`` per test, where set).
Also: task configurations at the edges, evaluation faults (issue 24, points 2-5); model files are fuzzed
in tests/test_fuzz.py.
"""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tissue_env.envs import PK, Biopsy, Therapy, TherapyEnv, Toxicity, preset
from tissue_env.sim import CellType, SimulationError

LONG = os.environ.get("TISSUE_FUZZ") == "1"
LONG_N = int(os.environ.get("TISSUE_FUZZ_EXAMPLES", "0"))   # with TISSUE_FUZZ=1: examples per test (0: each test's)
CFG = settings(max_examples=(LONG_N or 600) if LONG else 100, deadline=None, derandomize=not LONG,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
ACT = settings(max_examples=(LONG_N or 2000) if LONG else 150, deadline=None, derandomize=not LONG,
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
        event("random config: refused")
        return
    env = TherapyEnv(cfg)
    try:
        obs, _ = env.reset(seed=0)
    except SimulationError as e:            # a configuration that validates but cannot be relaxed says so
        # (naming the episode's seed, which TherapyEnv.reset draws from its generator seeded with 0)
        assert str(e).startswith("reset(seed=") and "the warm-up" in str(e), str(e)
        event("random config: reset refused (SimulationError)")
        return
    event("random config: ran")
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


# ------------------------------------------------------------------ task configurations at the edges
# issue 24, points 3 and 5: reward weights whose rewards overflow, ints beyond float range, numpy scalars,
# horizons without bound, f0 at its ends, many therapies and patient parameters (the corner check was
# exponential in them).  Each drawn configuration is built twice, once with numpy scalars where Python numbers
# were drawn: both refused with a ValueError naming what is wrong, or both the same configuration; it builds
# within a second, and an episode of it pays finite rewards (the failure charge to the horizon included).
EDGE = settings(max_examples=(LONG_N or 600) if LONG else 40, deadline=None, derandomize=not LONG,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
big = st.sampled_from([0, 1, 1e6, 1e6 + 1, 1e300, 1e308, 10 ** 400, -(10 ** 400), math.inf, math.nan])
weight = st.one_of(st.floats(0, 10), big)
unit = st.one_of(st.floats(0.01, 0.999), st.sampled_from([0.985, 0.99, 0.995, 0.999, 1.0, 10 ** 400]))
TH_PARAMS = ("a0", "p0", "gamma", "K", "lam", "r0", "v0", "Dr")


@st.composite
def edge_configs(draw):
    kw = {"n0": draw(st.integers(16, 100)), "control_interval": 0.05, "warmup": 0.2}
    if draw(st.booleans()):
        kw["reward"] = ("rw", {k: draw(weight) for k in draw(st.sets(st.sampled_from(
            ["fraction", "dose", "resident_loss", "solidity", "extinction", "failure"]), max_size=4))})
    if draw(st.booleans()):
        kw["horizon"] = draw(st.integers(1, 30) | st.sampled_from([10 ** 6, 10 ** 6 + 1, 10 ** 400]))
    if draw(st.booleans()):
        kw["f0"] = draw(unit)
    if draw(st.booleans()):
        kw["f_max"] = draw(unit)
    if draw(st.booleans()):
        kw["progression"] = draw(st.none() | unit)
    if draw(st.booleans()):
        kw["pk"] = ("pk", draw(st.floats(0.1, 20) | big), draw(st.floats(0.1, 5) | big))
    n_th = draw(st.integers(1, 6))
    kw["therapies"] = [("th", f"t{i}", draw(st.sampled_from(TH_PARAMS[:4])), draw(st.floats(-0.3, 0.3)),
                        draw(st.sampled_from(["add", "scale"])), draw(st.floats(0, 1)), draw(st.floats(0, 1) | big))
                       for i in range(n_th)]
    if draw(st.booleans()):
        vs = [(f"v{i}", {p: (0.0, draw(st.floats(0, 0.1))) for p in draw(st.sets(st.sampled_from(TH_PARAMS[:4]),
                                                                                 min_size=1, max_size=3))})
              for i in range(draw(st.integers(0, 2)))]
        kw["variation"] = ("var", vs, draw(st.floats(0, 0.3)), draw(st.sets(st.sampled_from(TH_PARAMS), min_size=1)))
    return kw


def _materialise(kw, wrap):
    """The drawn fields as TherapyConfig arguments; ``wrap``: numpy scalars for every real number drawn."""
    from tissue_env.envs import RewardWeights, Shift, Variant, Variation

    def num(v):
        if not wrap or isinstance(v, bool) or not isinstance(v, (int, float)):
            return v
        if isinstance(v, int):
            return np.int64(v) if -2 ** 63 <= v < 2 ** 63 else v
        return np.float64(v)

    out = {}
    for k, v in kw.items():
        if k == "reward":
            out[k] = RewardWeights(**{f: num(x) for f, x in v[1].items()})
        elif k == "pk":
            out[k] = PK(tau=num(v[1]), ec50=num(v[2]))
        elif k == "therapies":
            out[k] = tuple(Therapy(n, (Shift(p, num(m), mode),), selectivity=num(sel), cost=num(c))
                           for _, n, p, m, mode, sel, c in v)
        elif k == "variation":
            _, vs, spread, params = v
            out[k] = Variation(variants=tuple(Variant(n, {p: (num(a), num(b)) for p, (a, b) in sh.items()})
                                              for n, sh in vs), spread=num(spread), params=tuple(sorted(params)))
        else:
            out[k] = num(v)
    return out


def _outcome(kw, wrap):
    import time as _time

    t0 = _time.perf_counter()
    try:
        cfg = preset(**_materialise(kw, wrap))
    except ValueError as e:   # never OverflowError, TypeError: a ValueError naming the field and the range
        msg = str(e)
        assert "allowed" in msg and "=" in msg, msg
        assert "a real number" not in msg or not wrap, msg   # numpy scalars are real numbers
        return ("refused", msg.split(" = ")[0].split(":")[0])
    finally:
        assert _time.perf_counter() - t0 < 2.0, "construction took over 2 s (the corner check)"
    return ("ok", cfg)


@EDGE
@given(edge_configs(), st.integers(0, 3))
def test_fuzz_task_configurations_at_the_edges(kw, seed):
    a, b = _outcome(kw, False), _outcome(kw, True)
    assert a[0] == b[0] and (a[0] == "refused" or a[1] == b[1]), (a, b)   # numpy scalars: the same outcome
    if a[0] == "refused":
        event(f"edge config: refused ({a[1]})")
        return
    event("edge config: ran")
    cfg = a[1]
    env = TherapyEnv(cfg)
    try:
        env.reset(seed=seed)
    except SimulationError as e:
        assert "reset(seed=" in str(e)
        event("edge config: reset refused (SimulationError)")
        return
    ret = 0.0
    for _ in range(8):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert math.isfinite(r) and np.all(np.isfinite(obs)), (r, info)
        ret += r
        if term or trunc:
            break
    assert math.isfinite(ret) and info["control_step"] <= cfg.horizon
    assert 0 < info["f"] < 1 or info["reason"] != "running"   # a tissue with residents and a tumour


# ------------------------------------------------------------------------------------- evaluation faults
# issue 24, point 2: a fault at any episode (a killed or exiting worker, a KeyboardInterrupt or an exception
# in the agent), on any path (serial, forked workers, the vector env), ends within seconds with an
# EvaluationError that names the seed and keeps every finished episode, bit for bit a clean run's
FAULT = settings(max_examples=(LONG_N or 60) if LONG else 6, deadline=None, derandomize=not LONG,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
EVAL = dict(n0=40, horizon=3, control_interval=0.2, warmup=0.2)


@pytest.fixture(scope="module")
def clean_run():
    from agents import NoTherapy
    from tissue_env import evaluation as bench

    return {r["seed"]: r for r in bench.evaluate(lambda c: NoTherapy(c), "tissue_env/Therapy-v0", range(8),
                                                  overrides=EVAL)}


@FAULT
@given(path=st.sampled_from(["serial", "forked", "vector"]), n=st.integers(2, 8), bad=st.integers(0, 7),
       how=st.sampled_from(["sigkill", "exit", "os_exit", "keyboard", "error"]), chunk=st.integers(1, 3))
def test_fuzz_evaluation_faults(clean_run, path, n, bad, how, chunk):
    import sys
    import time as _time

    sys.path.insert(0, os.path.dirname(__file__))
    from _fault_fns import FailsOnCall, Faulty

    from agents import NoTherapy
    from tissue_env import evaluation as bench

    seeds = list(range(n))
    bad = bad % n
    if path == "serial" and how in ("sigkill", "exit", "os_exit"):
        how = "error"   # in this process: a kill would end the test run itself
    real = bench.run_episode
    bench.run_episode = lambda env, agent, s: real(env, Faulty(agent, how) if s == bad else agent, s)
    t0 = _time.monotonic()
    try:
        if path == "vector":   # fails inside the batched loop, at one of its ~3 n / 2 predict calls
            agent, kw = FailsOnCall(1 + (3 * bad + chunk) % (3 * ((n + 1) // 2))), dict(n_envs=2, workers=1)
        else:
            agent, kw = (lambda c: NoTherapy(c)), dict(workers=2 if path == "forked" else 1, chunk=chunk)
        try:
            bench.evaluate(agent, "tissue_env/Therapy-v0", seeds, overrides=EVAL, **kw)
        except (bench.EvaluationError, KeyboardInterrupt) as e:
            err = e
        else:
            assert path == "vector", "no fault raised"   # the vector path: every episode may have ended early
            event("evaluation fault: none reached (episodes ended early)")
            return
    finally:
        bench.run_episode = real
    assert _time.monotonic() - t0 < 30
    event(f"evaluation fault: {path} {type(err).__name__}")
    if isinstance(err, KeyboardInterrupt):
        assert path == "serial" and how == "keyboard"
    elif path != "vector":
        assert err.seed == bad and f"seed {bad}" in str(err)
    got = [r["seed"] for r in err.records]
    assert set(got).isdisjoint(err.pending) and set(got) | set(err.pending) == set(seeds) and got == sorted(got)
    assert all(r == clean_run[r["seed"]] for r in err.records)   # the very episodes of a clean run


# ------------------------------------------------------------ valid configurations run to a task outcome
# issue 33, point 3: 48 of 500 configurations drawn inside the documented ranges constructed and then raised
# ValueError at reset (the pressure law's homeostatic pressure was measured with steps that did not split when
# the guard asked), and others ended "error" after seconds of work (the substep budget refused a tissue that
# had stiffened).  A configuration the checks accept must reset, and run every episode to an outcome of the
# task (extinct, fixed, progression, toxicity, collapse, horizon), each control step within its bounded cost
# (TherapyConfig.max_substeps substeps per mechanics step: docs/numerics.md, "Bounded cost of a control step"),
# or be refused at construction.  A plain seeded loop (the counts are what the issue reports); TISSUE_FUZZ=1
# draws TISSUE_FUZZ_EXAMPLES (default 500) configurations from a random seed instead of 12 from seed 0.
TASK_OUTCOMES = ("extinct", "fixed", "progression", "toxicity", "collapse", "horizon")


def valid_config_fields(rng, long=False):
    """One configuration drawn inside the documented ranges (cell types of the paper's solid-to-liquid range,
    stiff ones included; both growth laws and samplers; patients' variation up to a spread of 0.35), small
    enough for CI: n0 <= 120, horizon <= 12 (with ``long``: <= 60)."""
    def ct(a0=(0.5, 1.5)):
        return CellType(a0=float(rng.uniform(*a0)), p0=float(rng.uniform(3.0, 4.5)),
                        K=float(rng.choice([0.5, 1.0, 2.0, 5.0, 10.0])), gamma=float(rng.choice([0.1, 1.0, 3.0, 10.0])),
                        v0=float(rng.uniform(0.0, 0.5)))
    from tissue_env.envs import Variation

    dt = float(rng.choice([0.005, 0.01, 0.02]))
    kw = dict(n0=int(rng.integers(30, 121)), resident=ct(), mutant=ct((0.4, 1.2)), f0=float(rng.uniform(0.05, 0.5)),
              geometry=str(rng.choice(["droplet", "scattered"])), growth_law=str(rng.choice(["area", "pressure"])),
              sampler=str(rng.choice(["exact", "bernoulli"])), relax=str(rng.choice(["lloyd", "template"])), dt=dt,
              control_interval=dt * int(rng.choice([10, 20, 50])), horizon=int(rng.integers(3, 61 if long else 13)),
              warmup=float(rng.choice([0.0, 0.5, 2.0])))
    if rng.random() < 0.3:
        kw["variation"] = Variation(spread=float(rng.uniform(0.0, 0.35)))
    if rng.random() < 0.2:
        kw.update(resistant=ct((0.8, 1.1)), f_resistant=0.1, mutation_rate=float(rng.uniform(0, 0.01)))
    return kw


def run_valid_config(kw, seed=0):
    """("refused", message) at construction, or ("ok", outcome, control steps) after one episode of random
    doses; raises AssertionError for anything else (a reset that raises, an "error" end, a step past its cost)."""
    try:
        cfg = preset(**kw)
    except ValueError as e:
        assert "allowed" in str(e), str(e)
        return ("refused", str(e))
    env = TherapyEnv(cfg)
    env.action_space.seed(seed)
    try:
        env.reset(seed=seed)
    except Exception as e:   # noqa: BLE001  any exception is what the test reports
        raise AssertionError(f"reset raised {type(e).__name__}: {e}") from None
    bound = cfg.steps_per_control * cfg.max_substeps
    while True:
        s0 = env.core.tissue.time_steps
        _obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert env.core.tissue.time_steps - s0 <= bound, (env.core.tissue.time_steps - s0, bound)
        assert math.isfinite(r)
        if term or trunc:
            break
    assert info["reason"] in TASK_OUTCOMES, (info["reason"], info["error"])
    return ("ok", info["reason"], info["control_step"])


def test_valid_configurations_reset_and_run_to_a_task_outcome():
    n = (LONG_N or 500) if LONG else 12
    rng = np.random.default_rng(None if LONG else 0)
    counts = {"refused": 0, "ok": 0}
    bad = []
    for i in range(n):
        kw = valid_config_fields(rng, LONG)
        try:
            counts[run_valid_config(kw)[0]] += 1
        except AssertionError as e:
            bad.append((i, kw, str(e)))
    assert not bad, f"{len(bad)} of {n} bad ({counts}): {bad[:3]}"
    assert counts["ok"] >= n // 2, counts   # most drawn configurations are accepted: the run path is exercised


def test_a_stiff_resident_with_the_pressure_law_resets_and_runs():
    """The issue's example: the homeostatic pressure of a gamma = 10 resident at dt = 0.01 is measured with
    steps the guard splits (as the episode's are), where it raised ValueError at every reset."""
    out = run_valid_config(dict(growth_law="pressure", resident=CellType(p0=3.3, gamma=10.0)))
    assert out[0] == "ok" and out[1] in TASK_OUTCOMES
