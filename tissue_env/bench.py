"""Evaluating policies on the therapy tasks: episodes on common seeds,
per-episode records, and paired comparisons (no RL library here: an agent
is anything with SB3's ``predict(obs, state, episode_start, deterministic)``).

``TRAIN_SEEDS`` and ``TEST_SEEDS`` are disjoint: tune and select on the
first, report on the second.  Paired differences use the same seeds for
both policies, so the initial tissue and the patient are shared and most
of the episode-to-episode variance cancels.
"""
from __future__ import annotations

import math
import multiprocessing as mp
from dataclasses import dataclass

import numpy as np

TRAIN_SEEDS = tuple(range(1000, 1200))      # for tuning, selecting constants, training
TEST_SEEDS = tuple(range(100_000, 100_200))  # for reporting only


def _make_env(task, overrides):
    from .envs.therapy_env import TherapyEnv, make_registered

    if isinstance(task, str):
        return make_registered(task, **(overrides or {}))
    return TherapyEnv(task, **(overrides or {}))


def run_episode(env, agent, seed):
    """One episode; returns a record dict (return, outcome, steps, doses, ...)."""
    obs, info = env.reset(seed=int(seed))
    state, start, ret, dose = None, True, 0.0, 0.0
    steps = 0
    while True:
        action, state = agent.predict(obs, state, np.array([start]), deterministic=True)
        start = False
        obs, r, term, trunc, info = env.step(action)
        ret += r
        steps += 1
        dose += float(np.sum(info["doses"]))
        if term or trunc:
            break
    return {"seed": int(seed), "return": float(ret), "outcome": info["reason"], "steps": steps,
            "sim_time": float(info["sim_time"]), "dose": dose, "toxicity": float(info.get("toxicity", 0.0)),
            "variant": info.get("variant", "")}


def _worker(args):
    task, overrides, factory, seeds = args
    env = _make_env(task, overrides)
    agent = factory(env.config)
    return [run_episode(env, agent, s) for s in seeds]


_JOB = None  # (task, overrides, factory) of the evaluation in flight: forked workers inherit it unpickled


def _forked(seeds):
    return _worker((*_JOB, seeds))


def evaluate(factory, task, seeds=TEST_SEEDS, overrides=None, workers=1, chunk=None):
    """Run ``factory(config)``'s agent on ``task`` (a registered id or a
    TherapyConfig) for every seed; returns the records in seed order.
    ``workers > 1`` spreads the seeds over forked processes (where fork
    exists; the factory is inherited, so a lambda will do)."""
    global _JOB
    seeds = list(seeds)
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
