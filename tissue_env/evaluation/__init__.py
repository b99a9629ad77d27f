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

The parts: :mod:`.episodes` (one episode and its record, the errors), :mod:`.vector` (through the native
vector env), :mod:`.forked` (over forked processes), :mod:`.stats` (what the benchmark reports); all of
their public names are importable from here.
"""
from __future__ import annotations

import math
import multiprocessing as mp

import numpy as np

from ..envs.patients import SPLITS, TEST_SEEDS, TRAIN_SEEDS, VALID_SEEDS  # the splits live with the envs
from .episodes import (  # noqa: F401  (_make_env, _record: used by tests and agents.planner)
    OUTCOMES,
    EvaluationError,
    NormalizedObservations,
    _agent,
    _describe,
    _episode,
    _failed,
    _job_name,
    _keep,
    _make_env,
    _play,
    _record,
    run_episode,
)
from .forked import _evaluate_forked
from .stats import (
    Interval,
    bootstrap_interval,
    normalized,
    outcomes,
    paired,
    returns,
    seed_mean,
    summary,
    t_interval,
    wilson,
)
from .vector import evaluate_vector

__all__ = ["SPLITS", "TRAIN_SEEDS", "VALID_SEEDS", "TEST_SEEDS", "OUTCOMES", "NormalizedObservations", "run_episode",
           "EvaluationError", "evaluate", "evaluate_vector", "Interval", "t_interval", "returns", "paired",
           "outcomes", "wilson", "bootstrap_interval", "normalized", "summary", "seed_mean", "constant_grid",
           "best_constants"]


def _serial(task, overrides, factory, seeds):
    """:func:`evaluate` in this process, one episode after another (``seeds``: seeds, or (seed, replicate)
    pairs)."""
    env = _make_env(task, overrides)
    agent = _agent(factory, env.config)
    out = [None] * len(seeds)
    for i, job in enumerate(seeds):
        try:
            out[i] = _play(run_episode, env, agent, job)
        except Exception as e:
            raise _failed(f"the episode of {_job_name(job)} failed: {_describe(e)}", seeds, out,
                          seed=_episode(job)[0]) from e
        except BaseException as e:   # Ctrl-C (or sys.exit) in this process: the caller's, kept as it is
            _keep(e, seeds, out)
            raise
    return out



def evaluate(agent, task, seeds=TEST_SEEDS, overrides=None, workers=1, chunk=None, n_envs=None, replicates=1,
             first_replicate=0):
    """Run ``agent`` (anything with SB3's ``predict``, or a factory
    ``agent(config)`` that builds one) on ``task`` (a registered id or a
    TherapyConfig) for every seed; returns the records (:func:`run_episode`)
    in seed order.  ``n_envs``: through the native vector env,
    :func:`evaluate_vector` (batched predict; ``workers`` lanes).  Otherwise
    ``workers > 1`` spreads the seeds over forked processes (where fork
    exists; the agent is inherited, so a lambda will do).  ``replicates``
    R > 1: every seed's patient R times, replicates 0 to R-1 of
    :func:`run_episode` (the same luck for every agent), the records
    seed-major (R per seed, replicate 0 first); ``first_replicate`` F:
    replicates F to F+R-1 instead (luck that an earlier choice did not see).

    Faults: the first episode that fails (an exception in the env or the
    agent; a worker that dies, e.g. SIGKILL by the OOM killer, ``sys.exit``
    or a ``KeyboardInterrupt`` raised in a worker) raises
    :class:`EvaluationError` naming its seed, with the episodes that had
    finished (``.records``) and the seeds still to run (``.pending``);
    (with ``replicates`` > 1: the ``(seed, replicate)`` pairs); the other
    workers are stopped (and workers end with the evaluating process, even a
    SIGKILLed one).  A Ctrl-C of the caller raises KeyboardInterrupt as it
    is, with the same ``.records`` and ``.pending``.

    :param agent: anything with SB3's ``predict``, or ``agent(config)`` that builds one.
    :param task: a registered id or a :class:`~tissue_env.envs.TherapyConfig`.
    :param seeds: the episodes' seeds (default: ``TEST_SEEDS``).
    :param overrides: TherapyConfig fields to override, or None.
    :param workers: forked worker processes (1: this process), or with ``n_envs`` the vector env's lanes.
    :param chunk: seeds handed to a worker at a time (default: a quarter of its share).
    :param n_envs: None, or the episodes in flight at once in the native vector env.
    :param replicates: the noise replicates per seed (an integer >= 1; 1: the seed's own episode; more than one
        is not taken with ``n_envs``: a vector env's lanes cannot be copied mid-episode).
    :param first_replicate: the first noise replicate played (an integer >= 0; 0: the seed's own episode first).
    :returns: the records (:func:`run_episode`), in seed order (a replicate's with ``replicate``).
    :raises EvaluationError: at the first episode that fails.
    :raises ValueError: for ``replicates`` not an integer >= 1 or ``first_replicate`` not one >= 0, or either
        with ``n_envs`` (before any episode).
    """
    from .._checks import integer, invalid

    factory = agent
    seeds = list(seeds)
    replicates = integer("replicates", replicates, 1)
    first = integer("first_replicate", first_replicate, 0)
    if replicates > 1 or first > 0:
        if n_envs is not None:
            raise invalid("n_envs", n_envs, "None with replicates > 1 or first_replicate > 0 (a vector env's lanes "
                          "cannot be copied mid-episode)")
        seeds = [(int(s), r) for s in seeds for r in range(first, first + replicates)]
    if n_envs is not None:
        return evaluate_vector(factory, task, seeds, overrides, n_envs=n_envs,
                               workers=None if workers <= 1 else workers)
    if workers <= 1 or len(seeds) < 2 or "fork" not in mp.get_all_start_methods():
        return _serial(task, overrides, factory, seeds)
    chunk = chunk or max(1, math.ceil(len(seeds) / (4 * workers)))
    return _evaluate_forked(task, overrides, factory, seeds, workers, chunk)


def constant_grid(k, levels):
    """Every constant dose vector with ``levels`` levels per therapy in [0, 1].

    :param k: the number of therapies.
    :param levels: the dose levels per therapy (``numpy.linspace(0, 1, levels)``).
    :returns: ``levels ** k`` tuples of doses.
    """
    import itertools

    g = np.linspace(0.0, 1.0, levels)
    return [tuple(float(x) for x in c) for c in itertools.product(g, repeat=k)]


def best_constants(make_constant, task, grid, seeds, top=1, overrides=None, workers=1):
    """Evaluate every dose vector of ``grid`` on ``seeds`` (:func:`evaluate`).

    :param make_constant: ``make_constant(config, doses)`` builds the agent that gives ``doses`` every step.
    :param task: a registered id or a TherapyConfig.
    :param grid: the dose vectors (e.g. :func:`constant_grid`).
    :param seeds: the episodes' seeds.
    :param top: how many of the best to return.
    :param overrides: TherapyConfig fields to override, or None.
    :param workers: forked worker processes per evaluation.
    :returns: ``[(doses, records)]`` of the ``top`` best by mean return, best first.
    """
    scored = []
    for d in grid:
        rec = evaluate(lambda cfg, d=d: make_constant(cfg, list(d)), task, seeds, overrides, workers)
        scored.append((float(returns(rec).mean()), d, rec))
    scored.sort(key=lambda x: -x[0])
    return [(d, rec) for _, d, rec in scored[:top]]
