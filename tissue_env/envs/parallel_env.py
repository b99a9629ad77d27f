"""``TherapyParallelEnv``: the therapy problem with one clinician per therapy
and, optionally, an adaptive tumour (PettingZoo Parallel API).

Agents: ``clinician_<therapy name>`` for each therapy, each with action
``Box(0, 1, (1,), float32)`` (its dose; ``action="symmetric"`` gives
``Box(-1, 1)`` and dose = (a + 1) / 2) and, with ``tumour=True``, ``tumour``
with action ``Box(-1, 1, (m,), float32)``: each control step the mutant's
parameters in ``config.tumour_shifts`` are offset by ``a_j * bound_j``
(within the bounds, not cumulative).  Every agent observes the same vector as
:class:`TherapyEnv` (plus, for all, the tumour's current offsets appended when
the tumour plays).  Clinicians share the reward of :class:`TherapyEnv`; the
tumour gets its negative (zero-sum): extinction is its loss, fixation its
win.  An agent missing from an action dict keeps its previous action.  At the
end of an episode (termination or truncation, for everyone at once) the agent
list is emptied.  AEC: ``pettingzoo.utils.conversions.parallel_to_aec``.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from tissue_env._checks import invalid

from .codec import ActionCodec, _real, _unmask, tolerance
from .config import TherapyConfig
from .core import TherapyCore
from .layout import obs_layout
from .rendering import FrameRenderer, check_render_mode, render_modes
from .therapy_env import _seed_from


class TherapyParallelEnv(ParallelEnv):
    """The therapy problem as a PettingZoo Parallel game: one clinician per
    therapy and, optionally, the tumour as an adaptive opponent.

    ## Description
    The same tissue, patients, therapies and rewards as :class:`TherapyEnv`
    (its card holds the model); each therapy is dosed by its own clinician
    agent (``clinician_<therapy name>``), who all share the reward, and with
    ``tumour=True`` a ``tumour`` agent offsets the mutant's parameters in
    ``config.tumour_shifts`` each step and gets the negative reward
    (zero-sum: extinction is its loss, fixation its win).

    ## Action Space
    A clinician: ``Box(0, 1, (1,), float32)`` (its dose; ``action="symmetric"``:
    ``Box(-1, 1)`` with dose = (a + 1) / 2).  The tumour: ``Box(-1, 1, (m,))``,
    the offset of parameter j being ``a_j * bound_j`` (within the bounds, not
    cumulative).  An agent missing from the action dict keeps its previous
    action; an invalid one raises ``ValueError`` naming the agent and element
    before anything moves.

    ## Observation Space
    Every agent sees :class:`TherapyEnv`'s vector, plus, when the tumour
    plays, its current offsets (``Box`` bounds: the layout's and +-bound).

    ## Rewards
    Clinicians: :class:`TherapyEnv`'s reward; the tumour: its negative.

    ## Starting State
    As :class:`TherapyEnv` (``reset(seed)`` draws the patient and the tissue).

    ## Episode End
    As :class:`TherapyEnv`, for everyone at once; the agent list is then
    emptied (so SuperSuit's ``black_death_v3`` is not needed; it also
    fails, taking an episode as over only when it is both terminated and
    truncated).  ``step()`` after the end raises ``RuntimeError``.  Step
    infos have :class:`TherapyEnv`'s keys; reset infos lack ``end``
    (SuperSuit merges the reset's info over the last step's).

    ## Arguments
    ``TherapyParallelEnv(config=None, tumour=False, render_mode=None)``;
    from a registered id: ``tissue_env.make_parallel(task_id, tumour=False,
    render_mode=None, **overrides)``.
    AEC: ``pettingzoo.utils.conversions.parallel_to_aec``.  For one shared
    policy: ``tissue_env.training.multiagent.IndicatedParallelEnv``.

    ## Version History
    - v0: clinicians per therapy, the adaptive tumour, the tasks' configurations.

    :param config: a :class:`~tissue_env.envs.TherapyConfig` (None: the default one), with a ``"vector"`` or
        ``"biopsy"`` observation and a ``"box"`` or ``"symmetric"`` action.
    :param tumour: add the adaptive ``tumour`` agent (needs ``config.tumour_shifts``).
    :param render_mode: None, ``"rgb_array"`` or ``"human"`` (needs matplotlib).
    :raises ValueError: for another config, observation or action mode, a tumour without shifts (or whose
        shifts give invalid cell types), or an invalid render mode.
    """

    metadata = {"render_modes": render_modes(), "render_fps": 10, "name": "tissue_env_therapy_v0",
                "is_parallelizable": True}

    def __init__(self, config: TherapyConfig | None = None, tumour=False, render_mode=None):
        if config is None:
            config = TherapyConfig()
        if not isinstance(config, TherapyConfig):
            raise invalid("config", config, "a TherapyConfig")
        if config.observation not in ("vector", "biopsy"):
            raise ValueError(f"config.observation = {config.observation!r} is invalid for TherapyParallelEnv; "
                             f"allowed: 'vector', 'biopsy'")
        if config.action not in ("box", "symmetric"):
            raise ValueError(f"config.action = {config.action!r} is invalid for TherapyParallelEnv; "
                             f"allowed: 'box', 'symmetric'")
        if not isinstance(tumour, bool):
            raise invalid("tumour", tumour, "True or False")
        if tumour and not config.tumour_shifts:
            raise ValueError("tumour = True needs config.tumour_shifts (a mapping {param: bound}); it is empty")
        if tumour:
            config.check_tumour_shifts()  # the tumour agent's bounds matter only when it plays
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = config
        self.codec = ActionCodec(config)
        self.render_mode = render_mode
        self.with_tumour = tumour
        self.core = TherapyCore(config, tumour=tumour)
        self.clinicians = [f"clinician_{t.name}" for t in config.therapies]
        self.possible_agents = self.clinicians + (["tumour"] if tumour else [])
        self.agents = []
        lay = obs_layout(config)
        n_obs = len(lay) + (len(config.tumour_shifts) if tumour else 0)
        lo, hi = lay.low, lay.high
        if tumour:
            b = np.array(list(config.tumour_shifts.values()), np.float32)
            lo, hi = np.concatenate([lo, -b]), np.concatenate([hi, b])
        self._obs_space = spaces.Box(lo, hi, (n_obs,), np.float32)
        lo = -1.0 if config.action == "symmetric" else 0.0
        self._act = {a: spaces.Box(lo, 1.0, (1,), np.float32) for a in self.clinicians}
        if tumour:
            self._act["tumour"] = spaces.Box(-1.0, 1.0, (len(config.tumour_shifts),), np.float32)
        self._last = {}
        self._env_rng = None
        self._renderer = FrameRenderer(self.metadata["render_fps"])

    def observation_space(self, agent):  # the same object every call (PettingZoo's test checks identity)
        """An agent's observation space (every agent's is the same).

        :param agent: one of ``possible_agents``.
        :returns: the ``Box``.
        :raises ValueError: for an unknown agent.
        """
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent):
        """An agent's action space.

        :param agent: one of ``possible_agents``.
        :returns: the ``Box`` (a clinician's: one dose; the tumour's: one offset per shifted parameter).
        :raises ValueError: for an unknown agent.
        """
        self._check_agent(agent)
        return self._act[agent]

    def _check_agent(self, agent):
        if agent not in self.possible_agents:
            raise invalid("agent", agent, f"{self.possible_agents}")

    def _observe(self):
        v = self.core.vector()
        if self.with_tumour:
            v = np.concatenate([v, np.array([self.core.tumour[p] for p in self.config.tumour_shifts], np.float32)])
        return {a: v.copy() for a in self.agents}

    def reset(self, seed=None, options=None):
        """Start an episode (every agent joins).

        :param seed: None (the env's generator goes on), or the seed that fixes the episodes from here.
        :param options: ignored (PettingZoo's signature).
        :returns: ``(observations, infos)``, dicts by agent.
        """
        if seed is not None or self._env_rng is None:
            self._env_rng = np.random.default_rng(seed)
        info = self.core.reset(_seed_from(self._env_rng))
        self.agents = list(self.possible_agents)
        self._last = {a: np.zeros(self._act[a].shape) if a == "tumour" else
                      np.array([self._act[a].low[0]]) for a in self.agents}
        obs = self._observe()
        if self.render_mode == "human":
            self.render()
        # without "end": SuperSuit's vector env merges the reset's info over the last step's, and "end" is how
        # the episode ended there (tissue_env.training.multiagent.RestoreTruncation reads it)
        info.pop("end")
        return obs, {a: dict(info) for a in self.agents}

    def _validated(self, agent, action):
        sp = self._act[agent]
        if isinstance(action, (dict, str, bytes)) or action is None:
            raise invalid(f"action of {agent!r}", action, f"{sp.shape[0]} real number(s)")
        action = _unmask(action, "", f"action of {agent!r}")
        try:
            a = np.asarray(action)
        except ValueError:
            raise ValueError(f"action of {agent!r} = {action!r} is ragged; allowed: {sp.shape[0]} real number(s)") \
                from None
        if a.dtype == object:
            vals = [_real(x) for x in a.ravel().tolist()]
            if all(v is not None for v in vals):
                a = np.array(vals, dtype=np.float64)
        if a.dtype.kind not in "iuf":
            raise invalid(f'action of {agent!r}', action, 'real numbers', why=f'dtype {a.dtype}')
        a = a.astype(np.float64).reshape(-1)
        if a.shape != sp.shape:
            raise ValueError(f"action of {agent!r} has shape {a.shape}; allowed: {sp.shape}")
        for j, v in enumerate(a.tolist()):
            tol = tolerance(float(sp.low[j]), float(sp.high[j]))
            if not np.isfinite(v) or v < sp.low[j] - tol or v > sp.high[j] + tol:
                raise invalid(f'action of {agent!r}[{j}]', v,
                              f'[{sp.low[j]:g}, {sp.high[j]:g}] (overshoots up to {tol:g} are clipped)')
        return np.clip(a, sp.low, sp.high)

    def step(self, actions):
        """One control step for every agent at once.

        :param actions: ``{agent: action}``; an agent left out keeps its previous action.
        :returns: ``(observations, rewards, terminations, truncations, infos)``, dicts by agent (emptied agent
            list at the end).
        :raises ValueError: for an agent that is not live, or an invalid action (before anything moves).
        :raises RuntimeError: after the episode's end.
        """
        if not self.agents:
            raise RuntimeError("step() after the episode ended; call reset()")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for {sorted(unknown)}: not live agents; allowed: {self.agents}")
        new = {a: self._validated(a, act) for a, act in actions.items()}  # all checked before anything changes
        self._last.update(new)
        doses = self.codec.doses(np.array([self._last[a][0] for a in self.clinicians]))  # the env's one mapping
        tumour = None
        if self.with_tumour:
            tumour = {p: float(self._last["tumour"][j]) * b
                      for j, (p, b) in enumerate(self.config.tumour_shifts.items())}
        reward, terminated, truncated, reason, err = self.core.step(doses, tumour)
        obs = self._observe()
        info = self.core.info(reason, err)
        rewards = {a: (-reward if a == "tumour" else reward) for a in self.agents}
        terms = {a: terminated for a in self.agents}
        truncs = {a: truncated for a in self.agents}
        infos = {a: dict(info) for a in self.agents}
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def render(self):
        """A frame of the tissue, as ``TherapyEnv.render``.

        :returns: an RGB array for ``"rgb_array"``, else None.
        """
        if self.render_mode is None:
            return None
        return self._renderer.render(self.core, self.render_mode)

    def close(self):
        """Close the render window, if any."""
        self._renderer.close()
