"""The one call every agent answers, and the plumbing between doses and actions.

``predict(observation, state=None, episode_start=None, deterministic=True)
-> (action, state)`` is Stable-Baselines3's signature: a model loaded with
``stable_baselines3.PPO.load(...)`` and a scripted agent from this package
are interchangeable in a loop.  Observations may be one vector
(``(d,)``) or a batch (``(n, d)``, as from a vector env); the action comes
back with the same leading shape.  Scripted agents decide doses in [0, 1]
per therapy and convert them to the env's action space (box, symmetric or
discrete) with :func:`action_from_doses`.

Memory.  A scripted agent that remembers (the reference policies, the
threshold) keeps one memory per batch entry (entry i of a batch of
observations is env i of a vector env) itself, so the everyday
``a, _ = agent.predict(obs)`` gives the same episode as passing ``state``
back.  Entry i starts a new episode, its memory forgotten, when
``episode_start[i]`` is true or when its observation is an episode's
first: its ``time_fraction`` entry (control step / horizon, the last of the
vector) is exactly 0, which only ``reset()`` gives (every step after it is
>= 1 / horizon).  A ``state`` passed in takes precedence over the kept
memory (SB3's loops pass it back; the result is the same).  Refused,
because which env is which is then unknown: a batch of another size than
the last one's while some entry still remembers an episode that has not
restarted, and (kept memory only) an observation whose ``time_fraction``
does not follow the remembered one by exactly one control step, as when
one agent is called from two envs in turn.  Pass ``state``, mark the
starts, use one agent per env, or call :meth:`Agent.reset`.
"""
from __future__ import annotations

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.codec import ActionCodec
from tissue_env.envs.config import TherapyConfig
from tissue_env.envs.layout import obs_layout


def action_from_doses(cfg: TherapyConfig, doses):
    """Doses in [0, 1] (k,) -> an action of the env's action space (the env's own codec).

    :param cfg: the env's TherapyConfig.
    :param doses: one dose per therapy, in [0, 1].
    :returns: the action (box, symmetric or discrete, as ``cfg.action`` says).
    """
    return ActionCodec(cfg).action(doses)


class Agent:
    """Base of the scripted agents: validates the observation, calls
    :meth:`doses` once per observation, converts to actions.

    :param config: the env's TherapyConfig (``env.unwrapped.config``), without an image-only observation.
    :raises ValueError: for another config, or ``observation="image"``.
    """

    name = "agent"

    def __init__(self, config: TherapyConfig):
        if not isinstance(config, TherapyConfig):
            raise invalid('config', config, "the env's TherapyConfig (env.unwrapped.config)")
        if config.observation == "image":
            raise ValueError("config.observation = 'image': scripted agents read the summary vector; "
                             "allowed: 'vector' or 'dict' (they use obs['vector'])")
        self.config = config
        self.k = len(config.therapies)
        self.layout = obs_layout(config)
        self.ix = self.layout.index          # observation entry by name, e.g. self.ix["f"]
        self.obs_dim = len(self.layout)
        self.codec = ActionCodec(config)
        self._state = None    # the memory of the entry being decided (what doses() reads and writes)
        self._memory = None   # per batch entry, between calls (see the module docstring)
        self._last_t = None   # each entry's last time_fraction (to tell an interleaved env from the next step)

    def doses(self, obs) -> np.ndarray:
        """The doses for one observation (what a subclass decides; its memory in ``self._state``).

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        raise NotImplementedError

    def reset(self):
        """Forget every batch entry's memory (a new episode starts for each on the next call)."""
        self._memory = None
        self._last_t = None

    def _batch(self, observation):
        """(batch (n, d) float64, was it one observation)."""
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
        return obs.reshape(-1, self.obs_dim), obs.ndim == 1

    def decide(self, batch, state=None, episode_start=None):
        """Doses for a batch of observation vectors, under the memory rules of the module docstring.

        :param batch: the observations, (n, d) float64.
        :param state: None (the kept memory), or the states :meth:`predict` returned, one per observation.
        :param episode_start: None, or one flag per observation: a new episode starts there.
        :returns: ``(list of n dose vectors, the new states)``.
        :raises ValueError: for states or flags of another length, or a batch whose envs are not the
            remembered ones (another size, or an interleaved env).
        """
        n = len(batch)
        starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(-1)
        if len(starts) != n:
            raise ValueError(f"episode_start has {len(starts)} entries for {n} observations; allowed: one per "
                             f"observation")
        starts = starts | (batch[:, -1] == 0.0)   # time_fraction 0: an episode's first observation
        memory = getattr(self, "_memory", None)
        if state is not None:
            state = list(state)
            if len(state) != n:
                raise ValueError(f"state has {len(state)} entries for {n} observations; allowed: the state "
                                 f"predict() returned for a batch of this size")
        elif memory is not None and len(memory) == n:
            state = list(memory)
            self._check_continues(batch, starts, state)
        else:
            if memory is not None and any(m is not None for m in memory) and not starts.all():
                raise ValueError(f"predict: a batch of {n} observation(s) after batches of {len(memory)}, without "
                                 f"state, while an episode is remembered: which env is which is unknown; allowed: "
                                 f"pass the state predict() returned, mark new episodes with episode_start, or call "
                                 f"agent.reset() first")
            state = [None] * n
        doses, new_state = [], []
        for i, o in enumerate(batch):
            self._state = None if starts[i] else state[i]
            doses.append(self.doses(o))
            new_state.append(self._state)
        self._memory = list(new_state)
        self._last_t = batch[:, -1].copy()
        return doses, new_state

    def _check_continues(self, batch, starts, memory):
        """Raise ValueError unless every remembered entry's observation is the next control step of the
        episode it remembers (its ``time_fraction`` one ``control_interval / horizon`` later, or the horizon).

        :param batch: the observations (n, d), time_fraction last.
        :param starts: which entries start an episode (their memory is dropped, nothing to check).
        :param memory: the kept memory, one entry per observation.
        :raises ValueError: naming the entry, its time_fraction and the one expected.
        """
        last = getattr(self, "_last_t", None)
        if last is None or len(last) != len(batch):
            return
        step = self.config.control_interval / self.config.horizon
        for i, o in enumerate(batch):
            if starts[i] or memory[i] is None:
                continue
            t, want = float(o[-1]), min(1.0, float(last[i]) + step)
            if abs(t - want) > 1e-6 and not (t == 1.0 and last[i] + step > 1.0 - 1e-6):
                raise ValueError(f"predict: observation {i} has time_fraction {t:.6g}, but the episode this agent "
                                 f"remembers for it was at {float(last[i]):.6g} (next: {want:.6g}): one agent "
                                 f"called from several envs in turn would mix their memories; allowed: one agent "
                                 f"per env, the state predict() returned passed back, or episode_start marking a "
                                 f"new episode")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3's call: the actions for one observation or a batch.

        :param observation: one observation (vector, or a dict with ``"vector"``) or a batch of them.
        :param state: None, or the state a previous call returned (one entry per observation).
        :param episode_start: None, or one flag per observation marking a new episode.
        :param deterministic: unused (scripted agents are deterministic).
        :returns: ``(action or batch of actions, state)``; the state is None for an agent without memory.
        :raises ValueError: for an observation of another shape or not finite, or the cases of :meth:`decide`.
        """
        batch, single = self._batch(observation)
        doses, new_state = self.decide(batch, state, episode_start)
        acts = [self.codec.action(d) for d in doses]
        out = acts[0] if single else np.array(acts)
        return out, (new_state if any(s is not None for s in new_state) else None)


class ParallelAdapter:
    """Dict-in/dict-out for :class:`~tissue_env.envs.TherapyParallelEnv`:
    ``predict({agent: obs}) -> ({agent: action}, state)``; each clinician gets
    its own therapy's dose from the wrapped single-env agent (the tumour, if
    present, is left to another policy: pass ``tumour`` to act for it).

    :param agent: the single-env :class:`Agent` whose doses the clinicians give.
    :param tumour: None, or a policy with ``predict`` for the ``tumour`` agent.
    """

    def __init__(self, agent: Agent, tumour=None):
        self.agent = agent
        self.tumour = tumour
        self.clinicians = [f"clinician_{t.name}" for t in agent.config.therapies]

    def predict(self, observations, state=None, episode_start=None, deterministic=True):
        """The actions of the live agents.

        :param observations: ``{agent: observation}`` of the parallel env.
        :param state: passed back as it is.
        :param episode_start: None, or a flag marking a new episode.
        :param deterministic: handed to the tumour's policy.
        :returns: ``({agent: action}, state)``.
        :raises ValueError: for observations that are not a dict.
        """
        if not isinstance(observations, dict):
            raise ValueError(f"observations: {type(observations).__name__}; allowed: a dict agent -> observation")
        live = [a for a in self.clinicians if a in observations]
        if not live and "tumour" not in observations:
            return {}, state
        any_obs = observations[live[0]] if live else observations["tumour"]
        vec = np.asarray(any_obs, np.float64)[: self.agent.obs_dim]  # the tumour's offsets are not for this agent
        # the wrapped agent's own memory (one entry: this env), a new episode found by episode_start or time 0
        (doses,), _ = self.agent.decide(vec[None], None, None if episode_start is None else
                                        np.asarray(episode_start, bool).reshape(-1)[:1])
        lo = -1.0 if self.agent.config.action == "symmetric" else 0.0
        out = {}
        for j, a in enumerate(self.clinicians):
            if a in observations:
                out[a] = np.array([doses[j] if lo == 0.0 else 2 * doses[j] - 1], np.float32)
        if "tumour" in observations and self.tumour is not None:
            out["tumour"], _ = self.tumour.predict(observations["tumour"], deterministic=deterministic)
        return out, state
