"""Evaluating policies on the therapy tasks: episodes on common seeds,
per-episode records, and paired comparisons (no RL library here: an agent
is anything with SB3's ``predict(obs, state, episode_start, deterministic)``).

Three disjoint patient sets (:data:`SPLITS`): ``TRAIN_SEEDS`` to train on
(and to pick a constant dose from a grid), ``VALID_SEEDS`` for everything a
training run chooses (learning curves, checkpoint choice, early stopping,
hyper-parameters, which agent family gets the long budget), ``TEST_SEEDS``
for reporting only: each final model meets them once
(:mod:`tissue_env.envs.patients`; ``TherapyConfig(patients="train")`` draws
every training episode's patient from a split).  Paired differences
use the same seeds for both policies, so the initial tissue and the patient
are shared and most of the episode-to-episode variance cancels.
"""
from __future__ import annotations

import math
import multiprocessing as mp
from dataclasses import dataclass

import numpy as np

from .envs.patients import SPLITS, TEST_SEEDS, TRAIN_SEEDS, VALID_SEEDS  # noqa: F401  (the splits live with the envs)


def _make_env(task, overrides):
    from .envs.therapy_env import TherapyEnv, make_registered

    if isinstance(task, str):
        return make_registered(task, **(overrides or {}))
    return TherapyEnv(task, **(overrides or {}))


OUTCOMES = ("extinct", "fixed", "progression", "toxicity", "collapse", "horizon", "error")


def _record(seed, ret, steps, dose, tox_max, info):
    return {"seed": int(seed), "return": float(ret), "outcome": info["reason"], "steps": steps,
            "sim_time": float(info["sim_time"]), "dose": dose, "toxicity": float(info.get("toxicity", 0.0)),
            "toxicity_max": tox_max, "variant": info.get("variant", "")}


def run_episode(env, agent, seed):
    """One episode; returns a record: return, outcome (the reason it ended),
    steps and sim_time (time to outcome), dose (sum of the doses given),
    toxicity (final) and toxicity_max, the patient's variant."""
    obs, info = env.reset(seed=int(seed))
    state, start, ret, dose, tox = None, True, 0.0, 0.0, 0.0
    steps = 0
    while True:
        action, state = agent.predict(obs, state, np.array([start]), deterministic=True)
        start = False
        obs, r, term, trunc, info = env.step(action)
        ret += r
        steps += 1
        dose += float(np.sum(info["doses"]))
        tox = max(tox, float(info.get("toxicity", 0.0)))
        if term or trunc:
            break
    return _record(seed, ret, steps, dose, tox, info)


def _agent(agent_or_factory, config):
    """An agent (anything with ``predict``) as given, or built by ``factory(config)``."""
    return agent_or_factory if hasattr(agent_or_factory, "predict") else agent_or_factory(config)


def _worker(args):
    task, overrides, factory, seeds = args
    env = _make_env(task, overrides)
    agent = _agent(factory, env.config)
    return [run_episode(env, agent, s) for s in seeds]


def evaluate_vector(factory, task, seeds, overrides=None, n_envs=8, workers=None):
    """:func:`evaluate` through the native vector env: ``n_envs`` episodes at
    a time, one batched ``predict`` per step for all of them (recurrent
    states and ``episode_start`` per env, as SB3 passes them), each env
    taking the next seed when its episode ends.  Every episode is the one
    ``run_episode`` gives for its seed (a deterministic agent, the same
    returns; tests/test_bench.py)."""
    from .envs.vector_env import TherapyVectorEnv

    seeds = [int(s) for s in seeds]
    if not seeds:  # as the serial path: no episodes, no records (and no vector env started)
        return []
    n = max(1, min(n_envs, len(seeds)))
    kw = dict(overrides or {})
    if isinstance(task, str):
        venv = TherapyVectorEnv(n, preset=task, workers=workers, **kw)
    else:
        venv = TherapyVectorEnv(n, config=task, workers=workers, **kw)
    try:
        agent = _agent(factory, venv.config)
        queue = list(reversed(seeds))
        seed_of = [queue.pop() if queue else None for _ in range(n)]
        res = venv.run_each([None if s is None else ("reset", s) for s in seed_of])
        obs = [r[0] if r is not None else None for r in res]
        blank = next(o for o in obs if o is not None)
        acc = [[0.0, 0, 0.0, 0.0] for _ in range(n)]  # return, steps, dose, max toxicity
        start = np.ones(n, dtype=bool)
        state, out = None, {}
        while any(s is not None for s in seed_of):
            batch = venv.batch_obs([o if o is not None else blank for o in obs])
            actions, state = agent.predict(batch, state, start.copy(), deterministic=True)
            live = [s is not None for s in seed_of]
            doses = venv.doses(actions)
            res = venv.run_each([("step", d) if a else None for d, a in zip(doses, live)])
            start[:] = False
            cmds = [None] * n
            for i, r in enumerate(res):
                if r is None:
                    continue
                o, rew, term, trunc, info = r
                a = acc[i]
                a[0] += rew
                a[1] += 1
                a[2] += float(np.sum(info["doses"]))
                a[3] = max(a[3], float(info.get("toxicity", 0.0)))
                obs[i] = o
                if term or trunc:
                    out[seed_of[i]] = _record(seed_of[i], a[0], a[1], a[2], a[3], info)
                    acc[i] = [0.0, 0, 0.0, 0.0]
                    seed_of[i] = queue.pop() if queue else None
                    if seed_of[i] is not None:
                        cmds[i] = ("reset", seed_of[i])
                        start[i] = True
            if any(c is not None for c in cmds):
                for i, r in enumerate(venv.run_each(cmds)):
                    if r is not None:
                        obs[i] = r[0]
    finally:
        venv.close()
    return [out[s] for s in seeds]


_JOB = None  # (task, overrides, factory) of the evaluation in flight: forked workers inherit it unpickled


def _forked(seeds):
    return _worker((*_JOB, seeds))


def evaluate(agent, task, seeds=TEST_SEEDS, overrides=None, workers=1, chunk=None, n_envs=None):
    """Run ``agent`` (anything with SB3's ``predict``, or a factory
    ``agent(config)`` that builds one) on ``task`` (a registered id or a
    TherapyConfig) for every seed; returns the records (:func:`run_episode`)
    in seed order.  ``n_envs``: through the native vector env,
    :func:`evaluate_vector` (batched predict; ``workers`` lanes).  Otherwise
    ``workers > 1`` spreads the seeds over forked processes (where fork
    exists; the agent is inherited, so a lambda will do)."""
    global _JOB
    factory = agent
    seeds = list(seeds)
    if n_envs is not None:
        return evaluate_vector(factory, task, seeds, overrides, n_envs=n_envs,
                               workers=None if workers <= 1 else workers)
    if workers <= 1 or len(seeds) < 2 or "fork" not in mp.get_all_start_methods():
        return _worker((task, overrides, factory, seeds))
    chunk = chunk or max(1, math.ceil(len(seeds) / (4 * workers)))
    parts = [seeds[i: i + chunk] for i in range(0, len(seeds), chunk)]
    _JOB = (task, overrides, factory)
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            out = pool.map(_forked, parts)
    finally:
        _JOB = None
    return [r for part in out for r in part]


@dataclass(frozen=True)
class Interval:
    mean: float
    lo: float
    hi: float
    n: int

    def __str__(self):
        return f"{self.mean:.2f} [{self.lo:.2f}, {self.hi:.2f}]"


def t_interval(x, level=0.95) -> Interval:
    """Mean and its t interval."""
    from scipy import stats

    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    m = float(x.mean())
    if n < 2:
        return Interval(m, -math.inf, math.inf, n)
    h = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return Interval(m, m - h, m + h, n)


def returns(records):
    return np.array([r["return"] for r in records])


def paired(a_records, b_records, level=0.95) -> Interval:
    """Mean of a - b over common seeds, with its t interval."""
    a = {r["seed"]: r["return"] for r in a_records}
    b = {r["seed"]: r["return"] for r in b_records}
    common = sorted(set(a) & set(b))
    if not common:
        raise ValueError("paired: the two sets of records share no seed")
    return t_interval([a[s] - b[s] for s in common], level)


def outcomes(records):
    out = {}
    for r in records:
        out[r["outcome"]] = out.get(r["outcome"], 0) + 1
    return out


def wilson(k, n, level=0.95):
    """Wilson score interval of a proportion k / n."""
    from scipy import stats

    if n == 0:
        return (0.0, 1.0)
    z = float(stats.norm.ppf(0.5 + level / 2))
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, c - h), min(1.0, c + h))


def bootstrap_interval(x, level=0.95, n_boot=4000, seed=0) -> Interval:
    """Mean and its percentile-bootstrap interval (resampling the episodes)."""
    x = np.asarray(x, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (n_boot, len(x)))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(float(x.mean()), float(lo), float(hi), len(x))


def normalized(mean, zero, one):
    """Score on the scale 0 = ``zero`` (no therapy), 1 = ``one`` (oracle or best reference)."""
    return (mean - zero) / (one - zero) if one != zero else math.nan


def summary(records, baseline=None, zero=None, one=None, level=0.95):
    """What the leaderboard reports for one agent on one task: mean return
    with its t and bootstrap intervals, outcome counts with Wilson intervals,
    mean time to outcome (control steps), dose and peak toxicity, and, with
    ``baseline`` (another agent's records), the paired difference on the
    common seeds; with ``zero`` and ``one`` (mean returns of no therapy and of
    the oracle or best reference) the normalised score."""
    ret = returns(records)
    n = len(records)
    out = {"n": n, "mean": t_interval(ret, level), "bootstrap": bootstrap_interval(ret, level),
           "steps": float(np.mean([r["steps"] for r in records])),
           "dose": float(np.mean([r["dose"] for r in records])),
           "toxicity_max": float(np.mean([r.get("toxicity_max", 0.0) for r in records])),
           "outcomes": {k: (v, wilson(v, n, level)) for k, v in sorted(outcomes(records).items())}}
    if baseline is not None:
        out["paired"] = paired(records, baseline, level)
    if zero is not None and one is not None:
        out["score"] = normalized(float(ret.mean()), zero, one)
    return out


def constant_grid(k, levels):
    """Every constant dose vector with ``levels`` levels per therapy in [0, 1]."""
    import itertools

    g = np.linspace(0.0, 1.0, levels)
    return [tuple(float(x) for x in c) for c in itertools.product(g, repeat=k)]


def best_constants(make_constant, task, grid, seeds, top=1, overrides=None, workers=1):
    """Evaluate every dose vector of ``grid`` on ``seeds``; returns
    [(doses, records)] of the ``top`` best by mean return, best first."""
    scored = []
    for d in grid:
        rec = evaluate(lambda cfg, d=d: make_constant(cfg, list(d)), task, seeds, overrides, workers)
        scored.append((float(returns(rec).mean()), d, rec))
    scored.sort(key=lambda x: -x[0])
    return [(d, rec) for _, d, rec in scored[:top]]
