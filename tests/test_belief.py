"""The observation-only planner: its belief finds what the observations say, and it plans on the belief alone."""
import numpy as np
import pytest

import agents.belief
import agents.planner
from agents import BeliefPlanner, NoTherapy
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import TEST_SEEDS, TRAIN_SEEDS, VALID_SEEDS

HIDDEN = "tissue_env/TherapyHidden-v0"


def test_the_belief_learns_the_hidden_phenotype_from_biopsies():
    """Untreated, two biopsies (taken at steps 0 and 5, read one step later) put the weight on the patient's true
    phenotype, which the belief never sees; its prior is training patients only."""
    env = make_registered(HIDDEN, horizon=12)
    pl = BeliefPlanner(particles=16)
    assert pl.prior_seeds == list(TRAIN_SEEDS[:16])
    assert not set(pl.prior_seeds) & (set(VALID_SEEDS) | set(TEST_SEEDS))
    off = NoTherapy(env.config)
    truths, sure = [], []
    for seed in VALID_SEEDS[:6]:
        pl.reset()
        obs, _ = env.reset(seed=seed)
        pl.observe(env)
        prior = pl.belief(lambda p: p.variant)
        assert 0.2 < prior.get("a0", 0.0) < 0.8   # both phenotypes in the prior
        for _ in range(7):
            obs, *_ = env.step(off.predict(obs)[0])
            pl.observe(env)
        truth = env.core.patient.variant
        truths.append(truth)
        sure.append(pl.belief(lambda p: p.variant).get(truth, 0.0))
    assert set(truths) == {"a0", "p0"}, truths   # both phenotypes among the patients
    assert min(sure) > 0.9, list(zip(truths, sure))
    assert np.isclose(pl.weights.sum(), 1.0) and len(pl.weights) == 16


def test_the_belief_planner_plans_on_particles_never_on_the_live_env(monkeypatch):
    """Every rollout and every particle is a copy of the prior's envs, never of the live one; and planning leaves
    the live episode as its actions alone make it (replayed on a fresh env: the same return and tissue)."""
    env = make_registered(HIDDEN, horizon=12)
    live = []
    real = agents.belief.copy_env

    def guarded(src, seed=None):
        assert src is not live[0], "the belief planner copied the live env"
        return real(src, seed=seed)

    monkeypatch.setattr(agents.belief, "copy_env", guarded)
    monkeypatch.setattr(agents.planner, "copy_env", guarded)
    pl = BeliefPlanner(particles=4, horizon=1, hold=4, candidates=2, futures=2, method="shooting", iterations=1)
    pl.reset()
    env.reset(seed=VALID_SEEDS[0])
    live.append(env.unwrapped)
    ret, actions = 0.0, []
    while True:
        a = pl.act(env)
        actions.append(a)
        _, r, term, trunc, _ = env.step(a)
        ret += r
        if term or trunc:
            break
    assert pl.resampled >= 1   # the belief moved
    replay = make_registered(HIDDEN, horizon=12)
    replay.reset(seed=VALID_SEEDS[0])
    assert sum(replay.step(a)[1] for a in actions) == ret
    np.testing.assert_array_equal(replay.core.tissue.positions, env.core.tissue.positions)


@pytest.mark.parametrize("kw,field", [({"particles": 1}, "particles"), ({"resample": 0.0}, "resample"),
                                      ({"resample": 1.5}, "resample"),
                                      ({"particles": 4, "prior_seeds": [1, 2]}, "prior_seeds"),
                                      ({"prior_seeds": "abc"}, "prior_seeds"), ({"futures": 0}, "futures")])
def test_bad_parameters_are_refused(kw, field):
    with pytest.raises(ValueError, match=field):
        BeliefPlanner(**kw)


def test_an_env_with_exact_observations_is_refused():
    env = make_registered("tissue_env/TherapyToxicity-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="biopsy"):
        BeliefPlanner(particles=2).act(env)


def test_with_no_particle_alive_it_falls_back_to_the_base_policy():
    """Every particle ended while the patient goes on: no belief to plan on, so the decision is the base policy's
    (counted in ``stranded``) instead of a failure mid-episode."""
    from agents import reference_policy

    env = make_registered(HIDDEN, horizon=12)
    pl = BeliefPlanner(particles=3, horizon=1, hold=1, candidates=2, futures=2, tail=1,
                       tail_policy=reference_policy(HIDDEN, env.config))
    twin = reference_policy(HIDDEN, env.config)   # the base policy on the same observations
    pl.reset()
    obs, _ = env.reset(seed=VALID_SEEDS[1])
    twin.predict(obs, episode_start=np.array([True]))
    obs, *_ = env.step(pl.act(env))
    assert pl.stranded == 0
    for e in pl._envs:   # every particle's episode over
        e.core.ended = "extinct"
    a = pl.act(env)
    assert pl.stranded == 1 and pl.lost == 1
    np.testing.assert_array_equal(a, twin.predict(obs)[0])
