"""An exact copy of a therapy env mid-episode (for planners and what-ifs).

:func:`copy_env` copies a :class:`~tissue_env.envs.TherapyEnv` at any
point of an episode: the tissue (positions, polarities, triangulation, cell
types, its counter-based noise stream: key and step counter, its growth and
stats), the simulation core (patient draws, doses, drug concentrations and
effects, toxicity memory, the tumour's offsets, the control-step counter,
the clinic's marker and biopsy queue and its random generator) and the
env's own reset streams (``np_random``, the patient split's draw).  Stepped
with the same actions, the copy gives the original's observations, rewards,
infos and tissue bit for bit to the end of the episode, and the two are
independent (stepping one never changes the other).

``copy_env(env, seed=s)`` gives the copy other random futures: its tissue's
noise (polarity noise, births, deaths, mutations), its clinic's (marker and
biopsy draws) and its reset streams are reseeded from ``s`` and the env's
current state, so that the same ``s`` from the same state gives the same
future (common random numbers for comparing candidate actions), another
``s`` another one, and the same ``s`` at another control step of the
episode another one again.

Built from what the env already holds, without changing it: the tissue
through :meth:`~tissue_env.sim.tissue.Tissue.copy` (its saved state: the
copy recomputes its geometry from the positions, the same values), the
rest with :func:`copy.deepcopy` (numpy generators copy their bit-generator
state), sharing only what never changes within an env (the frozen config,
the observation layout).
"""
from __future__ import annotations

import copy

import numpy as np

from tissue_env._checks import invalid

__all__ = ["copy_env"]

_MASK = (1 << 32) - 1


def _base(env):
    from .therapy_env import TherapyEnv

    base = getattr(env, "unwrapped", env)
    if not isinstance(base, TherapyEnv):
        raise invalid('env', env, "a TherapyEnv or a Gymnasium wrapper of one (gymnasium.make('tissue_env/...'))")
    return base


def _check_seed(seed):
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise invalid('seed', seed, "None (the original's random streams) or an integer >= 0")
    return int(seed)


def copy_env(env, seed: int | None = None):
    """An independent copy of ``env`` in its current state (mid-episode or not).

    :param env: a :class:`~tissue_env.envs.TherapyEnv`, or a Gymnasium
        wrapper of one (what ``gymnasium.make`` returns); wrappers are not
        copied: the copy is the bare env (``env.unwrapped``'s copy).
    :param seed: None: the copy keeps the original's random streams, so its
        continuation under the same actions is the original's bit for bit;
        an integer >= 0: the copy's future randomness (the tissue's noise,
        births and deaths, the clinic's marker and biopsies, later resets)
        is drawn from streams derived from ``seed`` and the env's current
        state (same seed and state: same future).
    :returns: a :class:`~tissue_env.envs.TherapyEnv` sharing only the
        immutable configuration with ``env``.  A ``render_mode="human"``
        env's copy renders nothing (``render_mode=None``): a planner's copies
        open no windows.
    :raises ValueError: ``env`` is not a TherapyEnv (or a wrapper of one), or
        ``seed`` is not None or an integer >= 0 (checked before anything is
        copied).
    """
    base = _base(env)
    seed = _check_seed(seed)
    from .rendering import FrameRenderer

    core = base.core
    # shared, never copied: what an env never changes after construction (the frozen config and what it fixes)
    memo = {id(base.config): base.config, id(core.cfg): core.cfg, id(core.layout): core.layout,
            id(core._index): core._index}
    if core.tissue is not None:
        memo[id(core.tissue)] = core.tissue.copy()
    memo[id(base._renderer)] = FrameRenderer(base._renderer.fps)
    new = copy.deepcopy(base, memo)
    if new.render_mode == "human":
        new.render_mode = None
    if seed is not None:
        _reseed(new, seed)
    return new


def _reseed(env, seed):
    """New random streams for the copy: its tissue's noise key, the clinic's generator, the reset streams."""
    core = env.core
    ent = [seed, 0x5EED]
    tis = core.tissue
    if tis is not None:   # the state the streams depart from: the tissue's key and step counter, the control step
        key = int(tis._key)
        ent += [key & _MASK, key >> 32, int(tis.time_steps), int(core.t)]
    tissue_ss, clinic_ss, reset_ss, draw_ss = np.random.SeedSequence(ent).spawn(4)
    if tis is not None:
        step = tis.time_steps
        tis.reseed([int(x) for x in tissue_ss.generate_state(4)])
        tis._step = step   # reseed restarts the counter; keep the clock (it only indexes the noise)
    if hasattr(core, "_bio_rng"):
        core._bio_rng = np.random.default_rng(clinic_ss)
    env._np_random = np.random.default_rng(reset_ss)
    draw = getattr(env, "_draw", None)
    if draw is not None and draw.rng is not None:
        draw.rng = np.random.default_rng(draw_ss)
