"""The SB3 pieces of training (need stable-baselines3): the torch-thread
callback, the training-only reward scale as a callback (what RL Zoo's files
name), and the reward scale as a vector-env wrapper."""
from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from tissue_env._checks import invalid

from . import torch_threads


class TorchThreads(BaseCallback):
    """Sets :func:`torch_threads` when training starts and logs the count
    (``train/torch_threads``): RL Zoo's hyper-parameter files name it as a
    ``callback`` so that ``rl_zoo3.train`` leaves the env its cores too (RL
    Zoo's own ``--num-threads`` defaults to torch's default)."""

    def __init__(self, n=None, verbose=0):
        super().__init__(verbose)
        self.n = n
        self.threads = None

    def _on_training_start(self):
        self.threads = torch_threads(self.n)
        self.logger.record("train/torch_threads", self.threads)

    def _on_step(self):
        return True


class VecScaleReward(VecEnvWrapper):
    """An SB3 vector env whose rewards are times ``scale`` (the vector twin of
    :class:`tissue_env.envs.wrappers.ScaleReward`, for vector envs that run
    their envs elsewhere, like the native one); episode returns logged by an
    inner ``VecMonitor`` stay unscaled."""

    def __init__(self, venv, scale=0.1):
        _check_scale("VecScaleReward.scale", scale)
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rew, done, info = self.venv.step_wait()
        return obs, (rew * self.scale).astype(np.float32), done, info


class ScaleTrainingReward(BaseCallback):
    """Scales the rewards the algorithm learns from, and nothing else: when
    training starts it wraps the model's training env in
    :class:`VecScaleReward`.  RL Zoo's files name it as a ``callback``
    rather than an ``env_wrapper``: RL Zoo applies an ``env_wrapper`` in
    ``enjoy`` and in its evaluation envs too, so their returns came out
    scaled (0.1 of the task's); a callback runs in training only.

    :param scale: the factor, a finite number > 0 (the benchmark's 0.1).
    :param verbose: SB3's verbosity.
    :raises ValueError: for a scale that is not a finite number > 0.
    """

    def __init__(self, scale=0.1, verbose=0):
        super().__init__(verbose)
        _check_scale("ScaleTrainingReward.scale", scale)
        self.scale = float(scale)

    def _on_training_start(self):
        env = self.model.env
        while isinstance(env, VecEnvWrapper):   # resumed learn() calls must not stack the scale
            if isinstance(env, VecScaleReward):
                return
            env = env.venv
        self.model.env = VecScaleReward(self.model.env, self.scale)

    def _on_step(self):
        return True


def _check_scale(field, scale):
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
        raise invalid(f"{field}", scale, "a real number in (0, inf)")
