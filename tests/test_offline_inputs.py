"""Issue 33, point 7: the offline learners and the OPE estimators refuse data they cannot use, before any
work, with a ValueError naming the field (or episode), the first bad entry and what is allowed.  Before: ``fit``
with one NaN reward or observation returned networks whose weights were all NaN, empty data failed with
numpy's "zero-size array"; OPE on empty data failed with "max() arg is an empty sequence", on a zero-length
episode with "negative dimensions", and NaN rewards or a behaviour probability of 0 gave NaN estimates
without a word."""
import math

import numpy as np
import pytest

from tissue_env.offline import learners, ope

N_ACT, K = 3, 1


def _transitions(n=40, d=4, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((n, d)).astype(np.float32)
    a = rng.integers(0, N_ACT, n)
    return {"obs": obs, "next_obs": np.roll(obs, -1, 0), "action": a.astype(np.int64),
            "doses": (a / (N_ACT - 1)).reshape(n, 1), "reward": -rng.random(n), "done": (np.arange(n) % 10) == 9,
            "episode": np.arange(n) // 10, "behaviour_prob": np.full(n, 1 / N_ACT), "t": np.arange(n) % 10}


def _fit(data, learner="bc"):
    return learners.fit(learner, data, N_ACT, K, steps=5, log_every=5, hyper={"hidden": 8, "batch": 8})


def test_fit_trains_on_clean_data_to_finite_weights():
    for learner in learners.LEARNERS:
        nets, meta = _fit(_transitions(), learner)
        assert all(bool(np.isfinite(p.detach().numpy()).all()) for net in nets.values() for p in net.parameters())


@pytest.mark.parametrize("field, index, value", [("reward", 17, math.nan), ("reward", 3, math.inf),
                                                 ("obs", 11, math.nan), ("next_obs", 25, -math.inf),
                                                 ("doses", 6, math.nan)])
def test_fit_refuses_a_non_finite_entry_naming_the_field_and_its_index(field, index, value):
    data = _transitions()
    data[field] = np.array(data[field], dtype=np.float64)
    if data[field].ndim == 2:
        data[field][index, -1] = value
    else:
        data[field][index] = value
    for learner in ("bc", "cql"):
        with pytest.raises(ValueError) as e:
            _fit(data, learner)
        msg = str(e.value)
        assert f"data[{field!r}]" in msg and f"transition {index}" in msg and "allowed" in msg, msg
        assert "finite" in msg, msg


def test_fit_refuses_empty_data_and_fields_that_do_not_fit():
    empty = {k: v[:0] for k, v in _transitions().items()}
    with pytest.raises(ValueError, match=r"data\['reward'\] is empty \(0 transitions\); allowed: at least one"):
        _fit(empty)
    data = _transitions()
    del data["reward"]
    with pytest.raises(ValueError, match=r"no field\(s\) \['reward'\]"):
        _fit(data)
    data = _transitions()
    data["action"][4] = N_ACT
    with pytest.raises(ValueError, match=r"data\['action'\].*transition 4: 3; allowed: grid indices in \[0, 2\]"):
        _fit(data)
    data = _transitions()
    data["reward"] = data["reward"][:-1]
    with pytest.raises(ValueError, match="different lengths"):
        _fit(data)


# -------------------------------------------------------------------------------------------------- OPE
def _episodes(n=6, T=3, seed=0):
    rng = np.random.default_rng(seed)
    return [{"obs": rng.standard_normal((T + 1, 2)), "action": rng.integers(0, N_ACT, T),
             "reward": -rng.random(T), "prob": np.full(T, 1 / N_ACT)} for _ in range(n)]


def _uniform(eps):
    return [np.full((len(e["action"]), N_ACT), 1 / N_ACT) for e in eps]


def _every_estimator(eps, probs):
    """Each OPE entry point on the episodes: (name, callable)."""
    q = np.zeros((sum(len(e["action"]) for e in eps), N_ACT))
    return [("importance", lambda: ope.importance(eps, probs)),
            ("doubly_robust", lambda: ope.doubly_robust(eps, probs, q)),
            ("fqe", lambda: ope.fqe(eps, [probs], N_ACT, steps=2, hidden=4, batch=4))]


def test_ope_runs_on_clean_episodes():
    eps = _episodes()
    probs = _uniform(eps)
    r = ope.importance(eps, probs)
    assert math.isfinite(r["pdis"]) and math.isfinite(r["wis"])
    assert math.isfinite(ope.doubly_robust(eps, probs, np.zeros((18, N_ACT))))
    values, _, _ = ope.fqe(eps, [probs], N_ACT, steps=2, hidden=4, batch=4)
    assert np.isfinite(values).all()


def test_ope_refuses_empty_data():
    for name, call in _every_estimator([], []):
        with pytest.raises(ValueError, match=f"{name}: no episodes \\(empty data\\); allowed: at least one"):
            call()


def test_ope_refuses_a_zero_length_episode():
    eps = _episodes()
    eps[2] = {"obs": np.zeros((1, 2)), "action": np.zeros(0, np.int64), "reward": np.zeros(0),
              "prob": np.zeros(0)}
    probs = _uniform(eps)
    for name, call in _every_estimator(eps, probs):
        with pytest.raises(ValueError, match=f"{name}: episode 2 has zero length"):
            call()


def test_ope_refuses_a_nan_reward_naming_the_episode_and_step():
    eps = _episodes()
    eps[4]["reward"][1] = math.nan
    for name, call in _every_estimator(eps, _uniform(eps)):
        with pytest.raises(ValueError, match=f"{name}: episode 4 has reward nan at step 1; allowed: finite"):
            call()


@pytest.mark.parametrize("p", [0.0, -0.2, 1.5, math.nan])
def test_ope_refuses_a_behaviour_probability_outside_0_1(p):
    eps = _episodes()
    eps[3]["prob"][2] = p
    probs = _uniform(eps)
    for name in ("importance", "doubly_robust"):
        call = dict(_every_estimator(eps, probs))[name]
        with pytest.raises(ValueError, match=f"{name}: episode 3 has behaviour probability {p!r} at step 2; "
                                             r"allowed: \(0, 1\]"):
            call()


def test_ope_refuses_candidate_distributions_that_do_not_match_the_episodes():
    eps = _episodes()
    with pytest.raises(ValueError, match="5 candidate distribution"):
        ope.importance(eps, _uniform(eps)[:5])
    with pytest.raises(ValueError, match="fqe: no candidate"):
        ope.fqe(eps, [], N_ACT, steps=2)
