"""``TherapyEnv``: mechanics-based therapy against an invading mutant, as a
Gymnasium environment.

Spaces (k = number of therapies; see :mod:`tissue_env.envs.core` for the
observation vector element by element):

- action ``"box"``: ``Box(0, 1, (k,), float32)``, the doses;
  ``"symmetric"``: ``Box(-1, 1, (k,), float32)``, dose = (a + 1) / 2 (what
  SB3 recommends); ``"discrete"``: ``Discrete(dose_levels ** k)``, action i
  -> doses from its base-``dose_levels`` digits, each level l -> l / (levels - 1).
  An action outside its space by more than 1e-6 (float32 rounding) or with a
  NaN raises ``ValueError``; within 1e-6 it is clipped.
- observation ``"vector"``: ``Box(lo, hi, (10 + k + 1,), float32)`` (bounds in
  :mod:`tissue_env.envs.core`);
  ``"image"``: ``Box(0, 255, (1, S, S) or (S, S, 1), uint8)``;
  ``"dict"``: ``Dict(vector=..., image=...)``.

Reward per control step: ``-w.fraction * f - w.dose * sum_i cost_i dose_i``,
plus ``w.extinction`` when the mutant dies out, minus ``w.fixation`` when
f >= f_max, minus ``w.collapse`` when N / n0 leaves ``n_bounds``.
``terminated`` on extinction, fixation or collapse; ``truncated`` at the
horizon or when the simulation fails numerically (then ``info["error"]``
holds the simulator's message and the observation is the last valid state).
``info``: reason ("running", "extinct", "fixed", "collapse", "horizon",
"error"), n, f, sim_time, control_step, flips, rebuilds, births, deaths, doses;
on the last step of an episode also ``end`` (= the reason).
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import TherapyConfig
from .core import TherapyCore, obs_bounds, obs_names, obs_size
from .rendering import FrameRenderer

ACTION_TOL = 1e-6


def _seed_from(rng) -> int:
    return int(rng.integers(0, 2 ** 63 - 1))


class TherapyEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, config: TherapyConfig | None = None, render_mode=None, **overrides):
        if config is None:
            from .config import preset

            config = preset("default", **overrides)
        elif overrides:
            import dataclasses

            unknown = sorted(set(overrides) - set(TherapyConfig.__dataclass_fields__))
            if unknown:
                raise ValueError(f"TherapyConfig has no field(s) {unknown}")
            config = dataclasses.replace(config, **overrides)
        if not isinstance(config, TherapyConfig):
            raise ValueError(f"config = {config!r} is invalid; allowed: a TherapyConfig")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode = {render_mode!r} is invalid; allowed: {self.metadata['render_modes']} "
                             f"or None")
        self.config = config
        self.render_mode = render_mode
        self.core = TherapyCore(config)
        self.action_space = action_space(config)
        self.observation_space = observation_space(config)
        self.observation_names = obs_names(config)  # what each element of the vector observation is
        self._renderer = FrameRenderer(self.metadata["render_fps"])

    # ------------------------------------------------------------- spaces
    def doses_from_action(self, action):
        return doses_from_action(self.config, self.action_space, action)

    def _obs(self):
        mode = self.config.observation
        if mode == "vector":
            return self.core.vector()
        if mode == "image":
            return self.core.image()
        return {"vector": self.core.vector(), "image": self.core.image()}

    # ------------------------------------------------------------ gym API
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        info = self.core.reset(_seed_from(self.np_random))
        if self.render_mode == "human":
            self.render()
        return self._obs(), info

    def step(self, action):
        if self.core.tissue is None:
            raise RuntimeError("step() before reset()")
        doses = self.doses_from_action(action)
        reward, terminated, truncated, reason, err = self.core.step(doses)
        obs = self._obs()
        info = self.core.info(reason, err)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        return self._renderer.render(self.core, self.render_mode)

    def close(self):
        self._renderer.close()


def make_registered(preset="tissue_env/Therapy-v0", render_mode=None, **overrides):
    """Entry point of the registered ids: the id's preset with ``overrides``
    (any TherapyConfig field) applied."""
    from . import ENV_IDS
    from .config import preset as make_preset

    name = ENV_IDS.get(preset, preset)
    return TherapyEnv(make_preset(name, **overrides), render_mode=render_mode)


def action_space(cfg: TherapyConfig):
    k = len(cfg.therapies)
    if cfg.action == "box":
        return spaces.Box(0.0, 1.0, (k,), np.float32)
    if cfg.action == "symmetric":
        return spaces.Box(-1.0, 1.0, (k,), np.float32)
    return spaces.Discrete(cfg.dose_levels ** k)


def observation_space(cfg: TherapyConfig):
    lo, hi = obs_bounds(cfg)
    vec = spaces.Box(lo, hi, (obs_size(cfg),), np.float32)
    s = cfg.image_size
    img = spaces.Box(0, 255, (1, s, s) if cfg.channels_first else (s, s, 1), np.uint8)
    return {"vector": vec, "image": img, "dict": spaces.Dict({"vector": vec, "image": img})}[cfg.observation]


def doses_from_action(cfg, space, action):
    """Validate an action and turn it into doses in [0, 1] (see the module note)."""
    k = len(cfg.therapies)
    if isinstance(space, spaces.Discrete):
        a = np.asarray(action)
        if a.size != 1 or not np.issubdtype(a.dtype, np.integer) and not (np.isfinite(a).all() and a == np.round(a)):
            raise ValueError(f"action = {action!r} is invalid; allowed: an integer in [0, {space.n - 1}]")
        i = int(a.reshape(()))
        if not 0 <= i < space.n:
            raise ValueError(f"action = {i} is invalid; allowed: an integer in [0, {space.n - 1}]")
        lv = cfg.dose_levels
        digits = [(i // lv ** j) % lv for j in range(k)]
        return np.array(digits, dtype=np.float64) / (lv - 1)
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (k,):
        raise ValueError(f"action has shape {a.shape}; allowed: ({k},), one dose per therapy "
                         f"{[t.name for t in cfg.therapies]}")
    lo, hi = float(space.low[0]), float(space.high[0])
    for j, v in enumerate(a.tolist()):  # plain floats: the message says nan, not np.float64(nan)
        if not math.isfinite(v) or v < lo - ACTION_TOL or v > hi + ACTION_TOL:
            raise ValueError(f"action[{j}] (therapy {cfg.therapies[j].name!r}) = {v!r} is invalid; allowed: "
                             f"[{lo:g}, {hi:g}]")
    a = np.clip(a, lo, hi)
    return (a + 1.0) / 2.0 if lo < 0 else a
