"""One episode and its record, the errors of an evaluation, and the observation normalisation a trained
model may need (:class:`NormalizedObservations`)."""
from __future__ import annotations

import numpy as np


def _make_env(task, overrides):
    """The env of a registered id or a TherapyConfig, with ``overrides`` (TherapyConfig fields) applied."""
    from ..envs.therapy_env import TherapyEnv, make_registered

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
        """The observation as the model saw it in training.

        :param obs: a raw observation (or a batch of them).
        :returns: the normalised, clipped observation, float32.
        """
        o = np.clip((np.asarray(obs, np.float64) - self.mean) / self.scale, -self.clip_obs, self.clip_obs)
        return o.astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """The model's ``predict`` on the normalised observation.

        :param obs: a raw observation (or a batch of them).
        :param state: the recurrent state, passed through.
        :param episode_start: the episode-start flags, passed through.
        :param deterministic: passed through.
        :returns: ``(action, state)`` as the model's ``predict`` returns them.
        """
        return self.model.predict(self.normalize(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


OUTCOMES = ("extinct", "fixed", "progression", "toxicity", "collapse", "horizon", "error")


def _record(seed, ret, steps, dose, tox_max, info):
    """An episode's record from what it gathered and its last info."""
    return {"seed": int(seed), "return": float(ret), "outcome": info["reason"], "steps": steps,
            "sim_time": float(info["sim_time"]), "dose": dose, "toxicity": float(info.get("toxicity", 0.0)),
            "toxicity_max": tox_max, "variant": info.get("variant", "")}


def run_episode(env, agent, seed, replicate=0):
    """One episode, the agent acting deterministically.

    A noise replicate (``replicate >= 1``) is the same patient from the same starting tissue with other luck:
    the env is reset with ``seed``, then the episode runs on
    :func:`copy_env(env, seed=replicate) <tissue_env.envs.copy_env>`, whose births, deaths, mutations,
    polarity noise and clinic draws come from streams of ``replicate`` (the same for every agent, so two
    agents' replicates start from common random numbers).  Replicate 0 is the seed's own episode.

    :param env: a :class:`~tissue_env.envs.TherapyEnv` (or an env with its reset, step and infos; a replicate
        needs a bare TherapyEnv: a copy carries no wrappers, so a wrapped env's observations would change form).
    :param agent: anything with SB3's ``predict(obs, state, episode_start, deterministic)``.
    :param seed: the episode's seed (an integer >= 0).
    :param replicate: 0 (the seed's own episode), or an integer >= 1: that noise replicate of it.
    :returns: the record: ``seed``, ``return``, ``outcome`` (the reason it ended), ``steps`` and ``sim_time``
        (time to outcome), ``dose`` (sum of the doses given), ``toxicity`` (final) and ``toxicity_max``, the
        patient's ``variant``; a replicate's also ``replicate``.
    :raises ValueError: for a replicate that is not an integer >= 0, or a replicate >= 1 of an env that is not a
        bare TherapyEnv (before the env is reset).
    """
    from .._checks import integer, invalid
    from ..envs.therapy_env import TherapyEnv

    replicate = integer("replicate", replicate, 0)
    if replicate and not isinstance(env, TherapyEnv):
        raise invalid("env", env, "a bare TherapyEnv (env.unwrapped) for a replicate >= 1: its copy carries no "
                      "wrappers")
    obs, info = env.reset(seed=int(seed))
    if replicate:
        from ..envs.snapshot import copy_env

        env = copy_env(env, seed=replicate)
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
    rec = _record(seed, ret, steps, dose, tox, info)
    if replicate:
        rec["replicate"] = replicate
    return rec


def _episode(job):
    """An evaluation's job as ``(seed, replicate)``: a seed alone is its own episode (replicate 0)."""
    return job if isinstance(job, tuple) else (job, 0)


def _play(run, env, agent, job):
    """One job of an evaluation through ``run`` (:func:`run_episode`, or what a caller patched in its place): a
    seed's own episode is called ``run(env, agent, seed)``, as before replicates existed, a replicate with its
    ``replicate`` keyword."""
    s, r = _episode(job)
    return run(env, agent, s, replicate=r) if r else run(env, agent, s)


def _job_name(job):
    """An evaluation's job in words: ``seed 5``, or ``seed 5, replicate 2``."""
    s, r = _episode(job)
    return f"seed {s}" + (f", replicate {r}" if isinstance(job, tuple) else "")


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
    evaluation.  The cause, where there is one, is chained (``__cause__``).

    :param message: what failed.
    :param seed: the failing episode's seed, or None.
    :param records: the finished episodes' records.
    :param pending: the seeds without a record.
    :param seeds: every episode in flight when it failed (default: ``[seed]``, or none).
    """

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
    """An exception as one line: its type and message."""
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__

