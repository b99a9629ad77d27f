"""Stable-Baselines3 on the native vector env: :class:`NativeVecEnv` is an
SB3 ``VecEnv`` whose envs run on :class:`~.vector_env.TherapyVectorEnv`'s
lanes (the calling process and worker processes that poll their pipes), so
SB3 gets the native speed-up instead of ``SubprocVecEnv``'s
(results/bench_env.md).  Needs stable-baselines3 (the ``rl`` extra).

SB3's conventions, as its ``DummyVecEnv`` of the same envs gives them, bit
for bit (tests/test_envs.py): an env whose episode ends is reset within the
same ``step`` and its last observation goes to
``info["terminal_observation"]``; ``info["TimeLimit.truncated"]`` is True when
the episode was cut at the horizon (or by a numerical failure) rather than
terminated; ``seed(s)`` seeds env i with ``s + i`` at the next ``reset()``;
rewards are float32.  :func:`make_sb3_vec_env` adds SB3's ``VecMonitor`` (the
episode returns and lengths SB3 logs) as ``make_vec_env`` adds ``Monitor``.

``get_attr`` answers for attributes every env shares (``config``,
``render_mode``, the spaces, ...: read from the env in this process);
``env_method`` runs ``render`` only; ``set_attr`` is refused (the envs live in
other processes and a config is frozen: make a new vec env).
"""
from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from .vector_env import TherapyVectorEnv


class NativeVecEnv(VecEnv):
    """Stable-Baselines3 ``VecEnv`` on :class:`~.vector_env.TherapyVectorEnv`'s
    lanes (the module docstring gives SB3's conventions it follows).

    ## Description
    ``n_envs`` therapy envs of ``env_id`` (or ``config``), stepped through the
    native lanes; what SB3's ``DummyVecEnv`` of the same envs would return,
    bit for bit, faster on several cores (results/bench_env.md).

    ## Action Space / Observation Space
    The single env's (SB3 batches them).

    ## Rewards
    The single env's, float32.

    ## Starting State
    ``seed(s)`` then ``reset()``: env i with ``s + i``.

    ## Episode End
    An env whose episode ends is reset in the same ``step``;
    ``info["terminal_observation"]`` holds its last observation and
    ``info["TimeLimit.truncated"]`` marks a horizon or numerical end.

    ## Arguments
    ``NativeVecEnv(env_id="tissue_env/Therapy-v0", n_envs=2, config=None,
    workers=None, backend="processes", render_mode=None, **overrides)``;
    :func:`make_sb3_vec_env` adds seeding and ``VecMonitor``.

    ## Version History
    - v0: SB3's VecEnv on the native lanes.
    """

    def __init__(self, env_id="tissue_env/Therapy-v0", n_envs=2, config=None, workers=None, backend="processes",
                 render_mode=None, **overrides):
        self.venv = TherapyVectorEnv(n_envs, config=config, preset=env_id, render_mode=render_mode,
                                     workers=workers, backend=backend, **overrides)
        self._actions = None
        super().__init__(n_envs, self.venv.single_observation_space, self.venv.single_action_space)

    # ----------------------------------------------------------- VecEnv API
    def reset(self):
        res = self.venv.reset_each(self._seeds, [o or None for o in self._options])
        self.reset_infos = [info for _, info in res]
        self._reset_seeds()
        self._reset_options()
        return self.venv.batch_obs([o for o, _ in res])

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        doses = self.venv.doses(self._actions)  # every action checked before any env moves
        self._actions = None
        res = self.venv.step_reset(doses)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        obs, infos = [], []
        for i, (o, r, term, trunc, info, after) in enumerate(res):
            rewards[i], dones[i] = r, term or trunc
            info = dict(info, **{"TimeLimit.truncated": bool(trunc and not term)})
            if after is not None:
                info["terminal_observation"] = o
                o, self.reset_infos[i] = after
            obs.append(o)
            infos.append(info)
        return self.venv.batch_obs(obs), rewards, dones, infos

    def close(self):
        self.venv.close()

    def get_images(self):
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def get_attr(self, attr_name, indices=None):
        value = getattr(self.venv.local_env, attr_name)  # AttributeError as SB3 expects for a missing one
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        raise NotImplementedError(f"set_attr({attr_name!r}): the envs of a NativeVecEnv live in worker processes "
                                  f"and their config is frozen; build a new NativeVecEnv with the change")

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        if method_name != "render":
            raise NotImplementedError(f"env_method({method_name!r}): a NativeVecEnv runs only 'render' on its envs")
        frames = self.get_images()
        return [frames[i] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(env_id="tissue_env/Therapy-v0", n_envs=2, seed=None, env_kwargs=None, monitor=True, **kw):
    """A :class:`NativeVecEnv` (seeded like SB3's ``make_vec_env``: env i with
    ``seed + i``), wrapped in ``VecMonitor`` unless ``monitor=False``."""
    venv = NativeVecEnv(env_id, n_envs, **dict(env_kwargs or {}), **kw)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv
