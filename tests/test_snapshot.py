"""copy_env: an exact, independent copy of a therapy env mid-episode; reseeded copies sample other futures."""
import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401  (registers the ids)
from tissue_env.envs import copy_env
from tissue_env.envs.therapy_env import TherapyEnv, make_registered

# one task per kind of memory: mutation + two tumour types, PK + toxicity, biopsies + patient variants,
# resident loss + solidity; each at its reference fidelity, horizon shortened to keep the test quick
TASKS = ["tissue_env/TherapyResistance-v0", "tissue_env/TherapyToxicity-v0", "tissue_env/TherapyHidden-v0",
         "tissue_env/TherapyCollateral-v0"]


def _same_info(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            assert a[k] == b[k], k


def _step_both(a, b, actions):
    """Step two envs with the same actions until the end (or the actions run out); assert every output and the
    tissue equal bit for bit; return the number of steps."""
    for i, act in enumerate(actions):
        oa, ra, ta, ua, ia = a.step(act)
        ob, rb, tb, ub, ib = b.step(act)
        np.testing.assert_array_equal(oa, ob, err_msg=f"observation at step {i}")
        assert ra == rb and ta == tb and ua == ub, i
        _same_info(ia, ib)
        ca, cb = a.unwrapped.core, b.unwrapped.core
        np.testing.assert_array_equal(ca.tissue.positions, cb.tissue.positions, err_msg=f"positions at step {i}")
        np.testing.assert_array_equal(ca.tissue.cell_types, cb.tissue.cell_types, err_msg=f"types at step {i}")
        if ta or ua:
            return i + 1
    return len(actions)


def _actions(env, n, seed):
    rng = np.random.default_rng(seed)
    return [rng.uniform(0, 1, env.action_space.shape).astype(np.float32) for _ in range(n)]


@pytest.mark.parametrize("task", TASKS)
def test_copy_continues_bitwise_to_the_end(task):
    env = gym.make(task, horizon=40)
    env.reset(seed=7)
    for a in _actions(env, 6, 1):
        env.step(a)
    cp = copy_env(env)
    assert isinstance(cp, TherapyEnv) and cp is not env.unwrapped
    assert cp.core.t == env.unwrapped.core.t == 6
    n = _step_both(env, cp, _actions(env, 40, 2))
    assert n >= 1
    assert cp.core.ended is not None and cp.core.ended == env.unwrapped.core.ended   # both ran to the same end


def test_copy_is_independent_of_the_original():
    env = make_registered("tissue_env/TherapyToxicity-v0", horizon=30)
    env.reset(seed=11)
    for a in _actions(env, 4, 3):
        env.step(a)
    pos0, t0, tox0 = env.core.tissue.positions, env.core.t, env.core.tox
    obs0 = env.observation()
    twin = copy_env(env)
    other = copy_env(env)
    for a in _actions(env, 10, 4):   # stepping one copy ...
        other.step(a)
    np.testing.assert_array_equal(env.core.tissue.positions, pos0)   # ... leaves the original where it was
    assert env.core.t == t0 and env.core.tox == tox0
    np.testing.assert_array_equal(env.observation(), obs0)
    _step_both(env, twin, _actions(env, 30, 5))   # and the original still continues as an untouched copy does


def test_reseeded_copies_sample_other_futures():
    env = make_registered("tissue_env/TherapyHidden-v0", horizon=30)   # noise, growth and biopsy draws
    env.reset(seed=5)
    for a in _actions(env, 3, 6):
        env.step(a)
    acts = _actions(env, 8, 7)

    def run(e):
        out = []
        for a in acts:
            obs, r, term, trunc, _ = e.step(a)
            out.append((obs.copy(), r, e.core.tissue.positions))
            if term or trunc:
                break
        return out

    a, a2, b = run(copy_env(env, seed=0)), run(copy_env(env, seed=0)), run(copy_env(env, seed=1))
    plain = run(copy_env(env))
    for x, y in zip(a, a2):   # the same seed from the same state: the same future
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[2], y[2])
    assert not np.array_equal(a[0][2], b[0][2])   # another seed: other noise from the first step on
    assert not np.array_equal(a[0][2], plain[0][2])   # and not the original's own stream
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(a, b))   # what the agent sees differs too
    assert env.core.t == 3   # the original has not moved


def test_copy_keeps_the_reset_streams():
    env = make_registered("easy", patients="valid")
    env.reset(seed=2)
    env.step(np.array([1.0, 0.0], np.float32))
    cp = copy_env(env)
    o1, _ = env.reset()   # the next patient of the split's draw, and the same env seed
    o2, _ = cp.reset()
    assert env.patient == cp.patient
    np.testing.assert_array_equal(o1, o2)


def test_bad_input_is_refused():
    env = make_registered("easy")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="env = "):
        copy_env(object())
    for bad in (-1, True, 1.5, "3"):
        with pytest.raises(ValueError, match="seed = "):
            copy_env(env, seed=bad)
