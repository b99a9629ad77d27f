"""The simulator-based planner: finds the known optimum of a sanity task, never disturbs the live env."""
import numpy as np
import pytest

from agents import ConstantDose, Planner
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import constant_grid, run_episode

SEEDS = (0, 1, 2)


def _planned(env, planner, seed):
    """(return, doses per step, actions) of one planned episode."""
    planner.reset()
    env.reset(seed=seed)
    ret, doses, actions = 0.0, [], []
    while True:
        a = planner.act(env)
        _, r, term, trunc, info = env.step(a)
        ret += r
        doses.append(info["doses"])
        actions.append(a)
        if term or trunc:
            return ret, np.array(doses), actions


def test_planner_finds_the_easy_scenes_optimum():
    """The easy scene: one therapy helps (raise the mutant's a0), one harms (feeds it); the best constant of a
    3 x 3 grid on these seeds is full dose of the first and none of the second, and the planner (which knows
    neither) gives that and scores at least as well on the same patients."""
    env = make_registered("easy")
    grid = constant_grid(2, 3)
    const = {d: np.mean([run_episode(env, ConstantDose(env.config, list(d)), s)["return"] for s in SEEDS])
             for d in grid}
    best = max(const, key=const.get)
    assert best == (1.0, 0.0)
    planner = Planner(horizon=3, hold=5, candidates=6, futures=2, iterations=1, seed=0)
    rets, all_doses = [], []
    for s in SEEDS:
        ret, doses, _ = _planned(env, planner, s)
        rets.append(ret)
        all_doses.append(doses)
    d = np.concatenate(all_doses)
    at_best = np.mean((d[:, 0] == 1.0) & (d[:, 1] == 0.0))
    assert at_best >= 0.85, (at_best, d.mean(axis=0))   # the optimum on most steps (measured: 0.93)
    assert d[:, 1].max() == 0.0   # never the harmful therapy
    # the episode's own noise is not the planner's, so a few steps off the optimum move the return by chance
    # (measured: -2.85 against -2.58; the next-best constant is below -5)
    assert np.mean(rets) >= const[best] - 0.5, (rets, const[best])
    assert np.mean(rets) > sorted(const.values())[-2] + 1.0   # clearly above every other constant


def test_planning_never_touches_the_live_env():
    """The live env's episode is the one its actions alone give: planning steps copies, not the env, and never
    draws from its random streams (the same actions replayed on a fresh env give the same episode)."""
    env = make_registered("tissue_env/TherapyHidden-v0", horizon=12)   # noise, growth, biopsies
    planner = Planner(horizon=2, hold=2, candidates=2, futures=1, method="shooting", iterations=1)
    ret, _, actions = _planned(env, planner, 50_000)
    assert env.core.t == len(actions)
    replay = make_registered("tissue_env/TherapyHidden-v0", horizon=12)
    replay.reset(seed=50_000)
    ret2 = sum(replay.step(a)[1] for a in actions)
    assert ret2 == ret
    np.testing.assert_array_equal(replay.core.tissue.positions, env.core.tissue.positions)


def test_hold_and_budget():
    env = make_registered("easy")
    env.reset(seed=0)
    p = Planner(horizon=2, hold=3, candidates=4, futures=2, iterations=2, seed=1)
    assert p.budget == 2 * 4 * 2 * 2
    first = p.act(env)
    for _ in range(2):   # held for hold steps, then planned again
        env.step(first)
        np.testing.assert_array_equal(p.act(env), first)
    assert p._now[1] == range(0, 3)
    env.step(first)
    p.act(env)
    assert p._now[1] == range(3, 6)
    env.reset(seed=1)   # a new episode (a new tissue) plans at once, though control step 0 was held before
    p.act(env)
    assert p._now[0] is env.core.tissue


@pytest.mark.parametrize("kw,field", [({"horizon": 0}, "horizon"), ({"hold": 1.5}, "hold"),
                                      ({"candidates": 1}, "candidates"), ({"futures": True}, "futures"),
                                      ({"iterations": 0}, "iterations"), ({"method": "ga"}, "method"),
                                      ({"method": "shooting", "iterations": 2}, "iterations"),
                                      ({"elite_frac": 0}, "elite_frac"), ({"fidelity": "slow"}, "fidelity"),
                                      ({"seed": -1}, "seed"), ({"switch_z": -1.0}, "switch_z"),
                                      ({"switch_z": float("nan")}, "switch_z"), ({"switch_z": True}, "switch_z")])
def test_bad_parameters_are_refused(kw, field):
    with pytest.raises(ValueError, match=f"{field} = "):
        Planner(**kw)


def test_planner_refuses_an_env_that_cannot_step():
    p = Planner(candidates=2, futures=1, iterations=1)
    with pytest.raises(ValueError, match="env = "):
        p.act(object())
    env = make_registered("easy")
    with pytest.raises(RuntimeError, match="before reset"):
        p.act(env)


class _Recorder:
    """A scripted tail policy that doses (1, 0) and records how many observations it was shown and whether each
    began an episode (its memory is the count since the episode's start)."""

    def __init__(self):
        self.starts = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.starts.append(bool(episode_start[0]))
        seen = 1 if episode_start[0] or state[0] is None else state[0] + 1
        return np.array([1.0, 0.0], np.float32), [seen]   # one observation in, one action out (SB3)


def test_a_tail_policy_scores_plans_by_where_they_leave_the_patient():
    """With a tail, every rollout goes on under the tail policy after its plan; the policy's memory follows the
    live episode from its first step (an act() joining mid-episode is refused), and the live env is untouched."""
    env = make_registered("easy")
    rec = _Recorder()
    planner = Planner(horizon=1, hold=5, candidates=2, futures=1, iterations=1, seed=0, tail=3, tail_policy=rec)
    ret, doses, _ = _planned(env, planner, 0)
    assert np.isfinite(ret) and len(doses) == env.config.horizon
    assert rec.starts.count(True) == 1   # the live episode's first observation, once
    assert len(rec.starts) > env.config.horizon   # the rollouts' tails asked it too
    planner.reset()
    env.reset(seed=1)
    env.step(env.action_space.sample())
    with pytest.raises(RuntimeError, match="tail policy has not seen"):
        planner.act(env)
    with pytest.raises(ValueError, match="tail_policy"):
        Planner(tail=1, tail_policy=object())


def test_the_tail_policy_itself_is_a_candidate():
    """With a tail policy, the policy run from now is weighed beside the dose sequences; where it wins, the
    planner follows it for the block (its very actions), so a rollout planner can only add to the policy."""
    env = make_registered("easy")
    best = ConstantDose(env.config, [1.0, 0.0])   # the easy scene's optimum
    planner = Planner(horizon=1, hold=5, candidates=2, futures=1, iterations=1, method="shooting", seed=3, tail=5,
                      tail_policy=best)
    planner.reset()
    env.reset(seed=0)
    followed = 0
    while True:
        a = planner.act(env)
        if planner._now[2] is None:   # the policy's block: its action, unchanged
            followed += 1
            assert np.array_equal(a, best.predict(env.unwrapped.observation())[0])
        *_, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    assert followed > 0


class _Worst:
    """A scripted tail policy that doses nothing (the easy scene's worst choice)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.array([0.0, 0.0], np.float32), state


def test_switch_z_leaves_the_base_policy_only_when_the_futures_are_sure():
    """The optimiser's curse: with ``switch_z`` the best candidate replaces the base policy only when its gain,
    paired future by future, is that many standard errors above 0.  A base policy that doses nothing is left
    at once under the plain rule (and at a modest z, the easy scene's better plans being clear); an unreachable
    z keeps it for the whole episode; ``switch_z=0`` is the plain rule."""
    def followed(z):
        env = make_registered("easy")
        planner = Planner(horizon=1, hold=5, candidates=4, futures=4, iterations=1, method="shooting", seed=3,
                          tail=5, tail_policy=_Worst(), switch_z=z)
        planner.reset()
        env.reset(seed=0)
        blocks = []
        while True:
            a = planner.act(env)
            blocks.append(planner._now[2] is None)
            *_, term, trunc, _ = env.step(a)
            if term or trunc:
                return blocks

    plain, modest, never = followed(0.0), followed(1.645), followed(1e9)
    assert all(never)                            # never sure enough: the base policy throughout
    assert not all(plain) and not all(modest)    # a clearly better plan is taken
    assert sum(modest) >= sum(plain)             # a stricter rule leaves the base policy no more often
