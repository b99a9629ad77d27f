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

    :param env_id: a registered id or preset name (without ``config``).
    :param n_envs: the number of envs.
    :param config: a :class:`~tissue_env.envs.TherapyConfig`, or None (``env_id`` decides).
    :param workers: the lanes (None: one per usable CPU, at most ``n_envs``).
    :param backend: ``"processes"`` or ``"threads"``.
    :param render_mode: None or ``"rgb_array"``.
    :param overrides: TherapyConfig fields and the vector env's other options.
    :raises ValueError: for an invalid option or field (:class:`~tissue_env.envs.vector_env.TherapyVectorEnv`).
    """

    def __init__(self, env_id="tissue_env/Therapy-v0", n_envs=2, config=None, workers=None, backend="processes",
                 render_mode=None, **overrides):
        self.venv = TherapyVectorEnv(n_envs, config=config, preset=env_id, render_mode=render_mode,
                                     workers=workers, backend=backend, **overrides)
        self._actions = None
        super().__init__(n_envs, self.venv.single_observation_space, self.venv.single_action_space)

    # ----------------------------------------------------------- VecEnv API
    def reset(self):
        """Reset every env (with the seeds and options set since the last reset).

        :returns: the batched observations.
        """
        res = self.venv.reset_each(self._seeds, [o or None for o in self._options])
        self.reset_infos = [info for _, info in res]
        self._reset_seeds()
        self._reset_options()
        return self.venv.batch_obs([o for o, _ in res])

    def step_async(self, actions):
        """Keep the actions for :meth:`step_wait`.

        :param actions: a batch with one action per env.
        """
        self._actions = actions

    def step_wait(self):
        """Step every env with the kept actions; an env whose episode ends is reset at once.

        :returns: ``(observations, rewards, dones, infos)`` as SB3 expects them.
        :raises RuntimeError: without a :meth:`step_async` before it.
        :raises ValueError: for an invalid action (no env moves).
        """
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
        """Close the vector env and its workers."""
        self.venv.close()

    def get_images(self):
        """Every env's frame.

        :returns: one RGB array per env (None each without ``render_mode="rgb_array"``).
        """
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def get_attr(self, attr_name, indices=None):
        """An attribute every env shares (read from the env in this process).

        :param attr_name: the attribute.
        :param indices: the envs (None: all).
        :returns: its value once per env asked for.
        :raises AttributeError: for an attribute the env does not have.
        """
        value = getattr(self.venv.local_env, attr_name)  # AttributeError as SB3 expects for a missing one
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        """Refused: the envs live in worker processes and their config is frozen.

        :param attr_name: the attribute.
        :param value: its value.
        :param indices: the envs.
        :raises NotImplementedError: always.
        """
        raise NotImplementedError(f"set_attr({attr_name!r}): the envs of a NativeVecEnv live in worker processes "
                                  f"and their config is frozen; build a new NativeVecEnv with the change")

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Run ``render`` on the envs (the only method a NativeVecEnv runs on them).

        :param method_name: ``"render"``.
        :param method_args: unused.
        :param indices: the envs (None: all).
        :param method_kwargs: unused.
        :returns: one frame per env asked for.
        :raises NotImplementedError: for another method.
        """
        if method_name != "render":
            raise NotImplementedError(f"env_method({method_name!r}): a NativeVecEnv runs only 'render' on its envs")
        frames = self.get_images()
        return [frames[i] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """No env is wrapped (they step on the native lanes).

        :param wrapper_class: the wrapper asked about.
        :param indices: the envs (None: all).
        :returns: False once per env asked for.
        """
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(env_id="tissue_env/Therapy-v0", n_envs=2, seed=None, env_kwargs=None, monitor=True, **kw):
    """A :class:`NativeVecEnv` (seeded like SB3's ``make_vec_env``: env i with
    ``seed + i``), wrapped in ``VecMonitor`` unless ``monitor=False``.

    :param env_id: a registered id or preset name.
    :param n_envs: the number of envs.
    :param seed: None, or the seed of env 0 (env i gets ``seed + i``) at the first reset.
    :param env_kwargs: TherapyConfig fields, as SB3's ``make_vec_env`` takes them.
    :param monitor: wrap it in ``VecMonitor`` (the episode returns and lengths SB3 logs).
    :param kw: :class:`NativeVecEnv`'s other options.
    :returns: the vec env.
    """
    venv = NativeVecEnv(env_id, n_envs, **dict(env_kwargs or {}), **kw)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv
