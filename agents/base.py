"""The one call every agent answers, and the plumbing between doses and actions.

``predict(observation, state=None, episode_start=None, deterministic=True)
-> (action, state)`` is Stable-Baselines3's signature: a model loaded with
``stable_baselines3.PPO.load(...)`` and a scripted agent from this package
are interchangeable in a loop.  Observations may be one vector
(``(d,)``) or a batch (``(n, d)``, as from a vector env); the action comes
back with the same leading shape.  Scripted agents decide doses in [0, 1]
per therapy and convert them to the env's action space (box, symmetric or
discrete) with :func:`action_from_doses`.
"""
from __future__ import annotations

import numpy as np

from tissue_env.envs.codec import ActionCodec
from tissue_env.envs.config import TherapyConfig
from tissue_env.envs.layout import obs_layout


def action_from_doses(cfg: TherapyConfig, doses):
    """Doses in [0, 1] (k,) -> an action of the env's action space (the env's own codec)."""
    return ActionCodec(cfg).action(doses)


class Agent:
    """Base of the scripted agents: validates the observation, calls
    :meth:`doses` once per observation, converts to actions."""

    name = "agent"

    def __init__(self, config: TherapyConfig):
        if not isinstance(config, TherapyConfig):
            raise ValueError(f"config = {config!r} is invalid; allowed: the env's TherapyConfig "
                             f"(env.unwrapped.config)")
        if config.observation == "image":
            raise ValueError("config.observation = 'image': scripted agents read the summary vector; "
                             "allowed: 'vector' or 'dict' (they use obs['vector'])")
        self.config = config
        self.k = len(config.therapies)
        self.layout = obs_layout(config)
        self.ix = self.layout.index          # observation entry by name, e.g. self.ix["f"]
        self.obs_dim = len(self.layout)
        self.codec = ActionCodec(config)

    def doses(self, obs) -> np.ndarray:  # one observation vector -> k doses in [0, 1]
        raise NotImplementedError

    def reset(self):
        """Forget per-episode memory (called on episode_start)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if isinstance(observation, dict):
            if "vector" not in observation:
                raise ValueError(f"observation is a dict with keys {sorted(observation)}; allowed: one with 'vector'")
            observation = observation["vector"]
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim not in (1, 2) or obs.shape[-1] != self.obs_dim:
            raise ValueError(f"observation has shape {obs.shape}; allowed: ({self.obs_dim},) or (n_envs, "
                             f"{self.obs_dim}) for this config's {self.k} therapies")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        batch = obs.reshape(-1, self.obs_dim)
        if state is None:
            state = [None] * len(batch)
        starts = np.zeros(len(batch), bool) if episode_start is None else np.asarray(episode_start, bool).reshape(-1)
        acts, new_state = [], []
        for i, o in enumerate(batch):
            if starts[i]:
                state[i] = None
            self._state = state[i]
            acts.append(self.codec.action(self.doses(o)))
            new_state.append(self._state)
        out = np.array(acts) if obs.ndim == 2 else acts[0]
        return out, (new_state if any(s is not None for s in new_state) else None)


class ParallelAdapter:
    """Dict-in/dict-out for :class:`~tissue_env.envs.TherapyParallelEnv`:
    ``predict({agent: obs}) -> ({agent: action}, state)``; each clinician gets
    its own therapy's dose from the wrapped single-env agent (the tumour, if
    present, is left to another policy: pass ``tumour`` to act for it)."""

    def __init__(self, agent: Agent, tumour=None):
        self.agent = agent
        self.tumour = tumour
        self.clinicians = [f"clinician_{t.name}" for t in agent.config.therapies]

    def predict(self, observations, state=None, episode_start=None, deterministic=True):
        if not isinstance(observations, dict):
            raise ValueError(f"observations: {type(observations).__name__}; allowed: a dict agent -> observation")
        live = [a for a in self.clinicians if a in observations]
        if not live and "tumour" not in observations:
            return {}, state
        any_obs = observations[live[0]] if live else observations["tumour"]
        vec = np.asarray(any_obs)[: self.agent.obs_dim]  # the tumour's offsets, if appended, are not for this agent
        doses = self.agent.doses(vec)
        lo = -1.0 if self.agent.config.action == "symmetric" else 0.0
        out = {}
        for j, a in enumerate(self.clinicians):
            if a in observations:
                out[a] = np.array([doses[j] if lo == 0.0 else 2 * doses[j] - 1], np.float32)
        if "tumour" in observations and self.tumour is not None:
            out["tumour"], _ = self.tumour.predict(observations["tumour"], deterministic=deterministic)
        return out, state
