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
import os
from dataclasses import dataclass

import numpy as np

from .envs.patients import SPLITS, TEST_SEEDS, TRAIN_SEEDS, VALID_SEEDS  # noqa: F401  (the splits live with the envs)


def _make_env(task, overrides):
    from .envs.therapy_env import TherapyEnv, make_registered

    if isinstance(task, str):
        return make_registered(task, **(overrides or {}))
    return TherapyEnv(task, **(overrides or {}))


class NormalizedObservations:
    """A model trained on normalised observations (SB3's ``VecNormalize``
    with ``norm_obs=True``), acting on raw ones: each observation is mapped to
    ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` with
    the statistics frozen at the end of training (saved in the model's
    ``final.json`` as ``obs_norm``), then handed to the model.  Spaces and
    recurrent state pass through.

    It lives with the evaluation (not in ``agents``, which re-exports it) so
    that the training library can wrap its checkpoints without importing
    the controllers above it.

    :param model: anything with SB3's ``predict`` and an ``observation_space``.
    :param mean: the observations' mean, of the model's observation shape.
    :param var: their variance (>= 0), same shape.
    :param epsilon: added to the variance before the square root (> 0).
    :param clip_obs: the bound of the normalised observation (> 0).
    :raises ValueError: for statistics of another shape, or not finite.
    """

    def __init__(self, model, mean, var, epsilon=1e-8, clip_obs=10.0):
        self.model = model
        self.mean = np.asarray(mean, np.float64)
        self.scale = np.sqrt(np.asarray(var, np.float64) + float(epsilon))
        self.clip_obs = float(clip_obs)
        if self.mean.shape != model.observation_space.shape or self.scale.shape != self.mean.shape:
            raise ValueError(f"obs_norm: mean {self.mean.shape} / var {self.scale.shape} do not match the model's "
                             f"observation space {model.observation_space.shape}")
        if not (np.all(np.isfinite(self.mean)) and np.all(np.isfinite(self.scale)) and np.all(self.scale > 0)
                and np.isfinite(self.clip_obs) and self.clip_obs > 0):
            raise ValueError(f"obs_norm: mean, var (>= 0), epsilon and clip_obs (> 0) must be finite; got mean "
                             f"{self.mean.tolist()}, sqrt(var + epsilon) {self.scale.tolist()}, clip_obs "
                             f"{self.clip_obs!r}")
        self.observation_space = model.observation_space
        self.action_space = model.action_space

    def normalize(self, obs):
        o = np.clip((np.asarray(obs, np.float64) - self.mean) / self.scale, -self.clip_obs, self.clip_obs)
        return o.astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.model.predict(self.normalize(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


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


class EvaluationError(RuntimeError):
    """An evaluation that could not finish, raised as soon as one episode fails (an exception in the env or
    the agent, or a worker process that died: SIGKILL as the OOM killer sends, ``sys.exit``, a
    ``KeyboardInterrupt`` raised in a worker).  ``seed``: the failing episode's seed (``seeds``: every episode
    in flight when a batched step failed; None when no episode was running); ``records``: the episodes that
    finished, in the order of the seeds asked for; ``pending``: the seeds without a record (the failing one
    included), so ``evaluate(agent, task, err.pending)`` resumes and ``err.records + that`` completes the
    evaluation.  The cause, where there is one, is chained (``__cause__``)."""

    def __init__(self, message, seed=None, records=(), pending=(), seeds=None):
        super().__init__(message)
        self.seed = seed
        self.seeds = [seed] if seeds is None and seed is not None else list(seeds or [])
        self.records = list(records)
        self.pending = list(pending)


def _partial(seeds, out):
    """(records finished, seeds pending) from ``out`` (one slot per seed, None where not finished)."""
    return [r for r in out if r is not None], [s for s, r in zip(seeds, out) if r is None]


def _failed(what, seeds, out, seed=None, in_flight=None):
    records, pending = _partial(seeds, out)
    return EvaluationError(f"evaluate: {what}; {len(records)} of {len(seeds)} episodes finished (kept in "
                           f".records; .pending lists the {len(pending)} seeds to run again)", seed=seed,
                           records=records, pending=pending, seeds=in_flight)


def _keep(exc, seeds, out):
    """A KeyboardInterrupt / SystemExit of the caller itself goes on as it is, with the finished episodes
    attached (``exc.records``, ``exc.pending``: as :class:`EvaluationError`'s)."""
    exc.records, exc.pending = _partial(seeds, out)


def _describe(exc):
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _serial(task, overrides, factory, seeds):
    env = _make_env(task, overrides)
    agent = _agent(factory, env.config)
    out = [None] * len(seeds)
    for i, s in enumerate(seeds):
        try:
            out[i] = run_episode(env, agent, s)
        except Exception as e:
            raise _failed(f"the episode of seed {s} failed: {_describe(e)}", seeds, out, seed=s) from e
        except BaseException as e:   # Ctrl-C (or sys.exit) in this process: the caller's, kept as it is
            _keep(e, seeds, out)
            raise
    return out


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
    out, seed_of = {}, []
    try:
        agent = _agent(factory, venv.config)
        queue = list(reversed(seeds))
        seed_of = [queue.pop() if queue else None for _ in range(n)]
        res = venv.run_each([None if s is None else ("reset", s) for s in seed_of])
        obs = [r[0] if r is not None else None for r in res]
        blank = next(o for o in obs if o is not None)
        acc = [[0.0, 0, 0.0, 0.0] for _ in range(n)]  # return, steps, dose, max toxicity
        start = np.ones(n, dtype=bool)
        state = None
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
    except Exception as e:   # one bad episode (or lane) must not discard the finished ones
        live = [s for s in seed_of if s is not None]
        done = [out.get(s) for s in seeds]
        raise _failed(f"a batched step failed with the episodes of seeds {live} in flight: {_describe(e)}", seeds,
                      done, seed=live[0] if len(live) == 1 else None, in_flight=live) from e
    except BaseException as e:
        _keep(e, seeds, [out.get(s) for s in seeds])
        raise
    finally:
        venv.close()
    return [out[s] for s in seeds]


_JOB = None  # (env, factory) of the evaluation in flight: forked workers inherit it unpickled
STOP_GRACE = 2.0   # seconds a stopped worker gets to exit after SIGTERM before SIGKILL


def _die_with_parent(parent_pid):
    """In a forked worker: exit when the evaluating process is gone (Linux: the kernel's parent-death signal,
    at once; elsewhere a watchdog thread, within ~0.25 s), and leave Ctrl-C to the parent."""
    import signal

    from .sweep import _watch_parent

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    _watch_parent(parent_pid)   # also covers a parent that died before the prctl above
    if os.getppid() != parent_pid:
        os._exit(1)


def _child(conn, parent_pid):
    """A forked worker: run the chunks of (index, seed) the parent sends, reporting each episode's start and
    record; an exception (any: KeyboardInterrupt and SystemExit too) is reported and ends the worker."""
    _die_with_parent(parent_pid)
    env, factory = _JOB
    i = None
    try:
        agent = _agent(factory, env.config)
        while True:
            work = conn.recv()
            if work is None:
                break
            for i, s in work:
                conn.send(("start", i))
                rec = run_episode(env, agent, s)
                conn.send(("done", i, rec))
            i = None
            conn.send(("idle",))
    except BaseException as e:   # reported to the parent, which raises EvaluationError naming the seed
        try:
            conn.send(("error", i, _describe(e)))
        except BaseException:
            pass
        os._exit(1)
    os._exit(0)


def _stop(procs):
    """End every worker still alive: SIGTERM, then SIGKILL after STOP_GRACE (a stopped one, too); reap all."""
    import time

    for p in procs:
        if p.is_alive():
            p.terminate()
    end = time.monotonic() + STOP_GRACE
    for p in procs:
        p.join(max(0.0, end - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join(5.0)


def _exit_text(code):
    import signal

    if code is None:
        return "ended"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"was killed by {name}" + (" (as the OOM killer does)" if name == "SIGKILL" else "")
    return f"exited with status {code}"


def _evaluate_forked(task, overrides, factory, seeds, workers, chunk):
    """:func:`evaluate` over ``workers`` forked processes, ``chunk`` seeds handed out at a time."""
    from multiprocessing.connection import wait

    global _JOB
    env = _make_env(task, overrides)   # a bad configuration is refused here, before any worker starts
    out = [None] * len(seeds)
    todo = [list(enumerate(seeds))[k: k + chunk] for k in range(0, len(seeds), chunk)]
    todo.reverse()
    ctx = mp.get_context("fork")
    procs, conns, running, alive = [], [], [], []
    _JOB = (env, factory)
    try:
        for _ in range(min(workers, len(todo))):
            a, b = ctx.Pipe()
            p = ctx.Process(target=_child, args=(b, os.getpid()), daemon=True)
            p.start()
            b.close()
            procs.append(p)
            conns.append(a)
            running.append(None)
            alive.append(True)
        for c in conns:
            c.send(todo.pop())

        def fail(w, what):
            i = running[w]
            s = seeds[i] if i is not None else None
            where = f"the episode of seed {s}" if s is not None else "a worker between episodes"
            return _failed(f"{where} failed in worker pid {procs[w].pid}: {what}", seeds, out, seed=s)

        def handle(w, msg):
            kind = msg[0]
            if kind == "start":
                running[w] = msg[1]
            elif kind == "done":
                out[msg[1]] = msg[2]
                running[w] = None
            elif kind == "error":
                running[w] = msg[1]
                raise fail(w, msg[2])
            elif todo:   # idle
                conns[w].send(todo.pop())
            else:
                conns[w].send(None)
                alive[w] = False

        while any(alive):
            ready = wait([c for c, a in zip(conns, alive) if a] + [p.sentinel for p, a in zip(procs, alive) if a])
            for w in range(len(procs)):
                if not alive[w]:
                    continue
                c = conns[w]
                if c in ready or procs[w].sentinel in ready:
                    try:
                        while alive[w] and c.poll():
                            handle(w, c.recv())
                    except (EOFError, OSError):
                        pass
                    if alive[w] and procs[w].sentinel in ready:   # gone without a word: killed, or os._exit
                        procs[w].join(1.0)
                        raise fail(w, f"the worker {_exit_text(procs[w].exitcode)}")
    except EvaluationError:
        _stop(procs)
        raise
    except BaseException as e:   # Ctrl-C in this process: stop the workers, keep what finished
        _stop(procs)
        _keep(e, seeds, out)
        raise
    finally:
        _JOB = None
        for c in conns:
            c.close()
    _stop(procs)
    return out


def evaluate(agent, task, seeds=TEST_SEEDS, overrides=None, workers=1, chunk=None, n_envs=None):
    """Run ``agent`` (anything with SB3's ``predict``, or a factory
    ``agent(config)`` that builds one) on ``task`` (a registered id or a
    TherapyConfig) for every seed; returns the records (:func:`run_episode`)
    in seed order.  ``n_envs``: through the native vector env,
    :func:`evaluate_vector` (batched predict; ``workers`` lanes).  Otherwise
    ``workers > 1`` spreads the seeds over forked processes (where fork
    exists; the agent is inherited, so a lambda will do).

    Faults: the first episode that fails (an exception in the env or the
    agent; a worker that dies, e.g. SIGKILL by the OOM killer, ``sys.exit``
    or a ``KeyboardInterrupt`` raised in a worker) raises
    :class:`EvaluationError` naming its seed, with the episodes that had
    finished (``.records``) and the seeds still to run (``.pending``);
    the other workers are stopped (and workers end with the evaluating
    process, even a SIGKILLed one).  A Ctrl-C of the caller raises
    KeyboardInterrupt as it is, with the same ``.records`` and ``.pending``."""
    factory = agent
    seeds = list(seeds)
    if n_envs is not None:
        return evaluate_vector(factory, task, seeds, overrides, n_envs=n_envs,
                               workers=None if workers <= 1 else workers)
    if workers <= 1 or len(seeds) < 2 or "fork" not in mp.get_all_start_methods():
        return _serial(task, overrides, factory, seeds)
    chunk = chunk or max(1, math.ceil(len(seeds) / (4 * workers)))
    return _evaluate_forked(task, overrides, factory, seeds, workers, chunk)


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
