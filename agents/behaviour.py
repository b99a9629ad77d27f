"""Behaviour policies of the offline track: clinicians whose logged
treatment records make the datasets (:mod:`tissue_env.offline.data`).

Each prescribes on the dose grid (:class:`tissue_env.offline.DoseGrid`) and
knows the probability of what it prescribed, which importance sampling needs:

- ``reference-low`` / ``reference-high``: the task's reference policy, each
  therapy's level drawn from a discretised Gaussian around the reference's
  dose (sigma 0.1 / 0.25 dose units);
- ``mixture``: a clinic of four clinicians, one drawn per patient (uniformly):
  the best constant dose of the task's grid (chosen on the validation
  patients: :func:`tissue_env.envs.catalog.best_constant`, package data, so
  an installed package and a checkout write the same records), half of
  every therapy, the
  threshold rule (full dose of the first therapy above a 15 % marker, off
  below 5 %), and the reference; each with the low noise (sigma 0.1), so
  every clinician's records have support on every level near its choice;
- ``random``: every grid level equally likely, every step.

A behaviour policy *is* its distribution: ``predict`` samples whatever
``deterministic`` says (an evaluator that wants its mode calls
:meth:`Behaviour.mode`).  The samples are reproducible: an episode's random
stream is seeded by the policy's ``seed`` and the episode's first
observation, so the same patient gets the same treatment in any worker.
After each ``predict``, ``last_p`` holds the distribution of each batch
entry, ``last_index`` the sampled grid indices and ``last_clinician`` who
prescribed (the mixture's clinician; 0 otherwise).
"""
from __future__ import annotations

import zlib

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.catalog import best_constant
from tissue_env.envs.config import TherapyConfig

from .base import Agent
from .reference import reference_policy
from .scripted import ConstantDose, Threshold

BEHAVIOURS = ("reference-low", "reference-high", "mixture", "random")
NOISE = {"low": 0.1, "high": 0.25}
MIXTURE = ("best-constant", "half-dose", "threshold", "reference")


class Behaviour(Agent):
    """A stochastic clinic on the dose grid: per patient one of ``clinicians``
    (agents, or None for uniform random) drawn with ``weights``; each step the
    chosen clinician's doses, each therapy's level drawn with noise ``sigma``.

    :param config: the env's TherapyConfig.
    :param name: the behaviour's name (it names the datasets).
    :param clinicians: agents (or None for uniform random), at least one.
    :param weights: their probabilities per patient (None: equal).
    :param sigma: the noise of each therapy's level on the grid (>= 0).
    :param seed: the seed of the draws (with the patient's first observation).
    :param labels: the clinicians' names (None: their ``name``, or "random").
    :param grid: the :class:`~tissue_env.offline.DoseGrid` (None: the config's default).
    :raises ValueError: for no clinicians, bad weights or sigma.
    """

    def __init__(self, config: TherapyConfig, name: str, clinicians, weights=None, sigma=0.1, seed=0,
                 labels=None, grid=None):
        from tissue_env.offline.grid import DoseGrid

        super().__init__(config)
        self.name = name
        self.clinicians = list(clinicians)
        if not self.clinicians:
            raise ValueError("clinicians = [] is invalid; allowed: at least one agent (or None for random)")
        w = np.full(len(self.clinicians), 1.0 / len(self.clinicians)) if weights is None else \
            np.asarray(weights, np.float64)
        if w.shape != (len(self.clinicians),) or not np.all(np.isfinite(w)) or w.min() < 0 or w.sum() <= 0:
            raise invalid('weights', weights, f'{len(self.clinicians)} numbers >= 0, not all 0')
        self.weights = w / w.sum()
        if not (np.isfinite(sigma) and sigma >= 0):
            raise invalid("sigma", sigma, "a finite number >= 0")
        self.sigma = float(sigma)
        self.seed = int(seed)
        self.labels = list(labels) if labels is not None else [getattr(c, "name", "random") if c is not None
                                                                 else "random" for c in self.clinicians]
        self.grid = grid or DoseGrid(config)
        self._log = []
        self.last_p = self.last_index = self.last_clinician = None

    def _start(self, obs):
        rng = np.random.default_rng([self.seed, zlib.crc32(np.ascontiguousarray(obs, np.float64).tobytes())])
        c = int(rng.choice(len(self.clinicians), p=self.weights)) if len(self.clinicians) > 1 else 0
        return {"rng": rng, "c": c, "inner": None}

    def distribution(self, obs):
        """This step's probabilities over the grid (advancing the clinician's memory; no sample drawn).

        :param obs: one observation vector.
        :returns: one probability per grid action.
        """
        st = self._state if self._state is not None else self._start(obs)
        inner = self.clinicians[st["c"]]
        if inner is None:
            p = np.full(self.grid.n, 1.0 / self.grid.n)
        else:
            inner._state = st["inner"]
            d = inner.doses(obs)
            st["inner"] = inner._state
            p = self.grid.noisy(d, self.sigma)
        self._state = st
        return p

    def doses(self, obs):
        """A grid action drawn from :meth:`distribution`, as doses.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        p = self.distribution(obs)
        st = self._state
        i = int(st["rng"].choice(self.grid.n, p=p))
        self._log.append((p, i, st["c"]))
        return self.grid.doses[i].copy()

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """``Agent.predict``, keeping each entry's probabilities, grid index and
        clinician (``last_p``, ``last_index``, ``last_clinician``).

        :param observation: one observation or a batch.
        :param state: None, or the state a previous call returned.
        :param episode_start: None, or one flag per observation marking a new episode.
        :param deterministic: unused (the draws are the behaviour; :meth:`mode` is its noiseless choice).
        :returns: ``(action or batch of actions, state)``.
        """
        self._log = []
        out = super().predict(observation, state, episode_start, deterministic)
        self.last_p = np.array([p for p, _, _ in self._log])
        self.last_index = np.array([i for _, i, _ in self._log], np.int64)
        self.last_clinician = np.array([c for *_, c in self._log], np.int64)
        return out

    def mode(self, observation, state=None, episode_start=None):
        """The most probable grid action (the behaviour without its noise, rounded to the grid).

        :param observation: one observation or a batch.
        :param state: None, or the state a previous call returned.
        :param episode_start: None, or one flag per observation marking a new episode.
        :returns: the action, or a batch of them.
        """
        self.predict(observation, state, episode_start)
        acts = [self.grid.action(int(np.argmax(p))) for p in self.last_p]
        single = np.ndim(observation if not isinstance(observation, dict) else observation["vector"]) == 1
        return acts[0] if single else np.array(acts)


def behaviour_policy(task_id: str, name: str, config: TherapyConfig, seed: int = 0) -> Behaviour:
    """The behaviour policy ``name`` (one of :data:`BEHAVIOURS`) of a task (an id of ``tissue_env.envs.ENV_IDS``
    with a reference policy) on the env's ``config``.

    :param task_id: the task's registered id.
    :param name: one of :data:`BEHAVIOURS`.
    :param config: the env's TherapyConfig.
    :param seed: the seed of the behaviour's draws.
    :returns: the :class:`Behaviour`.
    :raises ValueError: for an unknown behaviour, or a task without a reference policy.
    """
    if name not in BEHAVIOURS:
        raise invalid("behaviour", name, f"{list(BEHAVIOURS)}")
    k = len(config.therapies)
    if name.startswith("reference-"):
        return Behaviour(config, name, [reference_policy(task_id, config)], sigma=NOISE[name.split("-")[1]],
                         seed=seed, labels=["reference"])
    if name == "random":
        return Behaviour(config, name, [None], sigma=0.0, seed=seed, labels=["random"])
    clinicians = [ConstantDose(config, best_constant(task_id)), ConstantDose(config, [0.5] * k),
                  Threshold(config), reference_policy(task_id, config)]
    return Behaviour(config, name, clinicians, sigma=NOISE["low"], seed=seed, labels=list(MIXTURE))
