"""``TherapyEnv``: mechanics-based therapy against an invading tumour, as a
Gymnasium environment (see the class docstring)."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tissue_env._checks import invalid

from .codec import ACTION_TOL, ActionCodec
from .config import TherapyConfig
from .core import TherapyCore
from .layout import obs_layout
from .patients import PatientDraw
from .rendering import FrameRenderer, check_render_mode, render_modes

__all__ = ["TherapyEnv", "ACTION_TOL", "action_space", "observation_space", "doses_from_action", "make_registered"]


def _seed_from(rng) -> int:
    return int(rng.integers(0, 2 ** 63 - 1))


def _is_seed(seed) -> bool:
    """An episode seed: an integer >= 0 (Python's or numpy's, not a bool)."""
    return isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)) and seed >= 0


class TherapyEnv(gym.Env):
    """Therapy control of a mechanically advantaged tumour in a Self-Propelled
    Voronoi tissue.

    ## Description
    A confluent tissue of ``n0`` Voronoi cells in a periodic box holds a
    droplet of mutant cells whose preferred area or perimeter gives them an
    edge: cells divide and die at rates set by their own mechanics
    (``rb - rd = lam (a - a0)``), so an untreated mutant takes over.  Each
    control step the clinician sets the dose of every therapy; a therapy
    shifts mechanical parameters of the cells it acts on (e.g. raises the
    mutant's preferred area), with side effects on the residents set by its
    selectivity.  Depending on the task: a resistant clone the therapy does
    not move, pharmacokinetics (doses fill a concentration that decays),
    dose-limiting toxicity, resident loss and loss of solidity charged,
    patients that differ, and biopsies instead of exact measurements.  The
    tasks and what makes each one hard: ``tissue_env.envs.TASKS``.

    ## Action Space
    ``action="box"``: ``Box(0, 1, (k,), float32)``, one dose per therapy;
    ``"symmetric"``: ``Box(-1, 1, (k,))``, dose = (a + 1) / 2;
    ``"discrete"``: ``Discrete(dose_levels ** k)``.  An overshoot of at
    most 1 % of the box's width (0.01 of a dose) is clipped; further out,
    NaN, wrong shape or type: ``ValueError`` naming the element, the value
    and the range (:mod:`tissue_env.envs.codec`).

    ## Observation Space
    ``"vector"``: exact per-type summaries, float32 ``Box``; ``"biopsy"``: a
    noisy burden marker every step and a sampled biopsy every few steps;
    ``"image"``: ``Box(0, 255, (1, S, S), uint8)`` cell types;
    ``"dict"``: ``{"vector", "image"}``.  Every entry of the vector by name:
    ``env.observation_names`` (:mod:`tissue_env.envs.layout`).

    ## Rewards
    Minus, per control step, ``fraction * tumour fraction + dose * sum_i
    cost_i dose_i`` (+ ``resident_loss * max(0, 1 - N_r / N_r0)`` + ``solidity
    * fluidity`` where the task charges them).  A failure (fixation,
    progression, dose-limiting toxicity, collapse) is charged the largest
    per-step payment for every step left to the horizon, so failing early
    never pays; extinction ends the episode with nothing more to pay.

    ## Starting State
    ``reset(seed)`` draws the patient (variant and size of the mutant's
    advantage, ±spread of the tissue's parameters, toxicity sensitivity)
    from the seed, builds a random tissue relaxed by Lloyd steps, places the
    tumour as a central droplet (a resistant fraction of it picked at
    random), and relaxes it ``warmup`` time units without growth.  The same
    seed gives the same episode bit for bit.

    ## Episode End
    Terminated: extinction (no tumour cell left), fixation (tumour fraction
    >= ``f_max``), progression (>= ``progression``), toxicity (T above its
    limit), collapse (N / n0 outside ``n_bounds``).  Truncated: the horizon,
    or a numerical failure of the simulator (``info["error"]`` holds its
    message; the observation is the last valid state, never NaN; charged like
    a failure, so that no policy gains by driving the tissue into a state the
    integrator cannot follow).
    ``info["reason"]`` names it; ``info["end"]`` is ``""`` until the last
    step, then the reason (every info of a configuration has the same keys).
    ``step()`` after the end raises ``RuntimeError`` (call ``reset()``).

    ## Arguments
    ``TherapyEnv(config=None, render_mode=None, **overrides)``: a
    :class:`~tissue_env.envs.TherapyConfig` (default: the "default"
    preset), with any of its fields overridden;
    ``gymnasium.make("tissue_env/<Task>-v0", **overrides)`` does the same for
    a registered id.  ``render_mode``: ``"rgb_array"`` (a frame of the
    tissue coloured by type, with dose bars), ``"human"`` (a matplotlib
    window: needs the ``plot`` extra) or ``None``.

    ## Version History
    - v0: the therapy tasks (resistance, toxicity, collateral, hidden
      phenotype) and the sanity presets; failures charged to the horizon.

    :param config: a :class:`~tissue_env.envs.TherapyConfig` (None: the "default" preset).
    :param render_mode: None, ``"rgb_array"`` or ``"human"`` (needs matplotlib).
    :param overrides: TherapyConfig fields to replace in ``config`` (or in the default preset).
    :raises ValueError: for a config that is not a TherapyConfig, an invalid field or render mode.
    :raises UnknownFieldError: for an override that names no TherapyConfig field.
    """

    metadata = {"render_modes": render_modes(), "render_fps": 10}   # "human" where matplotlib is

    def __init__(self, config: TherapyConfig | None = None, render_mode=None, **overrides):
        if config is None:
            from .presets import preset

            config = preset("default", **overrides)
        elif overrides:
            import dataclasses

            if not isinstance(config, TherapyConfig):
                raise invalid("config", config, "a TherapyConfig")
            from .config import check_fields

            check_fields(overrides)
            config = dataclasses.replace(config, **overrides)
        if not isinstance(config, TherapyConfig):
            raise invalid("config", config, "a TherapyConfig")
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = config
        self.render_mode = render_mode
        self.core = TherapyCore(config)
        self.codec = ActionCodec(config)
        self.action_space = self.codec.space
        self.observation_space = observation_space(config)
        self.observation_names = list(obs_layout(config).names)  # what each element of the vector observation is
        self._renderer = FrameRenderer(self.metadata["render_fps"])
        self._draw = PatientDraw(config.patients) if config.patients is not None else None
        self.patient = None   # the seed of the episode's patient (with config.patients: the drawn one)

    # ------------------------------------------------------------- spaces
    def doses_from_action(self, action):
        """The doses an action gives (validated as :meth:`step` validates it).

        :param action: an action of the env's action space.
        :returns: the doses, one per therapy in [0, 1].
        :raises ValueError: for an invalid action, naming the element, the value and the range.
        """
        return self.codec.doses(action)

    def observation(self):
        """The current observation (what reset and step return)."""
        mode = self.config.observation
        if mode in ("vector", "biopsy"):
            return self.core.vector()
        if mode == "image":
            return self.core.image()
        return {"vector": self.core.vector(), "image": self.core.image()}

    # ------------------------------------------------------------ gym API
    def reset(self, *, seed=None, options=None):
        """Start an episode: draw the patient and build and relax the tissue.

        :param seed: None, or an integer >= 0 that fixes the episode (with ``config.patients``: restarts the
            patient draws).
        :param options: ignored (Gymnasium's signature).
        :returns: ``(observation, info)``.
        :raises ValueError: for a seed that is not None or an integer >= 0.
        """
        if seed is not None:
            if not _is_seed(seed):
                raise invalid('reset: seed', seed, 'None or an integer >= 0', width=80)
            seed = int(seed)
        if self._draw is not None:   # a patient of the configured split: the episode is that patient's
            seed = self._draw.next(seed)
        self.patient = seed
        super().reset(seed=seed)
        info = self.core.reset(_seed_from(self.np_random))
        if self.render_mode == "human":
            self.render()
        return self.observation(), info

    def step(self, action):
        """One control step: the action's doses for ``control_interval`` time units.

        :param action: an action of the env's action space.
        :returns: ``(observation, reward, terminated, truncated, info)``.
        :raises ValueError: for an invalid action (nothing has changed).
        :raises RuntimeError: before ``reset()``, after the episode's end, or after an interrupted step.
        """
        self.core.check_steppable()   # after reset, before the end, not left unusable by an interrupted step
        return self.step_doses(self.codec.doses(action))  # validated before anything changes

    def step_doses(self, doses):
        """One control step with doses already validated by ``codec.doses`` (what :meth:`step` does after
        its checks): the vector env's lanes call it with the rows of a batch validated as a whole.
        Interrupted (Ctrl-C) within the tissue's step: the env is as before the call (``TherapyCore.step``);
        later, once the step has advanced: unusable until reset() (every step raises RuntimeError saying so).

        :param doses: one dose per therapy in [0, 1], as ``codec.doses`` returns them.
        :returns: ``(observation, reward, terminated, truncated, info)``.
        """
        t0 = self.core.t
        try:
            reward, terminated, truncated, reason, err = self.core.step(doses)
            obs = self.observation()
            info = self.core.info(reason, err)
        except BaseException as e:
            if self.core.t != t0 and self.core.unusable is None:   # stepped, but the caller never saw it
                self.core.unusable = (f"the step from control step {t0} interrupted by {type(e).__name__} after "
                                      f"it had advanced")
            raise
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        """A frame of the tissue coloured by type, with a dose bar per therapy.

        :returns: an RGB array (H, W, 3) for ``"rgb_array"``; None for ``"human"`` (drawn) or no render mode.
        :raises RuntimeError: before ``reset()``.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        return self._renderer.render(self.core, self.render_mode)

    def close(self):
        """Close the render window, if any."""
        self._renderer.close()


def make_registered(preset="tissue_env/Therapy-v0", render_mode=None, **overrides):
    """Entry point of the registered ids: the id's preset with ``overrides`` applied.

    :param preset: a registered id or a preset name.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param overrides: TherapyConfig fields, or ``fidelity`` (a level of :data:`~tissue_env.envs.config.FIDELITY`).
    :returns: the :class:`TherapyEnv`.
    """
    from . import ENV_IDS
    from .presets import preset as make_preset

    name = ENV_IDS.get(preset, preset)
    return TherapyEnv(make_preset(name, **overrides), render_mode=render_mode)


def action_space(cfg: TherapyConfig):
    """The action space of a configuration.

    :param cfg: the TherapyConfig.
    :returns: a Gymnasium space.
    """
    return ActionCodec(cfg).space


def observation_space(cfg: TherapyConfig):
    """The observation space of a configuration.

    :param cfg: the TherapyConfig.
    :returns: a Gymnasium space (a ``Box``, or a ``Dict`` for ``observation="dict"``).
    """
    lay = obs_layout(cfg)
    vec = spaces.Box(lay.low, lay.high, (len(lay),), np.float32)
    s = cfg.image_size
    img = spaces.Box(0, 255, (1, s, s) if cfg.channels_first else (s, s, 1), np.uint8)
    return {"vector": vec, "biopsy": vec, "image": img, "dict": spaces.Dict({"vector": vec, "image": img})}[
        cfg.observation]


def doses_from_action(cfg, space, action):
    """Validate an action and turn it into doses in [0, 1] (see :mod:`tissue_env.envs.codec`).

    :param cfg: the TherapyConfig.
    :param space: unused (the configuration's own action space decides).
    :param action: the action.
    :returns: the doses, one per therapy.
    :raises ValueError: for an invalid action.
    """
    return ActionCodec(cfg).doses(action)
