"""What every training path shares (needs the ``rl`` extra): the torch
thread default, the reward scale as a vector-env wrapper, and RL Zoo's
callback for both.

Torch threads.  SB3's policies here are small MLPs (64 x 64): torch's
intra-op threads buy them nothing, while each extra thread competes with the
env lanes (the native vector env runs envs in this process and in worker
processes, one per core) for the same cores.  Measured: PPO through
``python -m tissue_env.training.sb3`` on the toxicity task trained at ~200 env
steps/s with torch's default of one thread per core and 660-870 with one
thread on a 2-core machine (results/train_throughput.md measures it side by
side).  So every training path calls :func:`torch_threads` first: one thread
unless ``TISSUE_TORCH_THREADS`` (or an explicit argument) says otherwise,
and writes the count it set into the run's metadata.
"""
from __future__ import annotations

import math
import os

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

DEFAULT_TORCH_THREADS = 1
THREADS_ENV = "TISSUE_TORCH_THREADS"


def torch_threads(n=None) -> int:
    """Set torch's intra-op thread count: ``n``, else ``$TISSUE_TORCH_THREADS``,
    else :data:`DEFAULT_TORCH_THREADS`; returns the count torch now uses."""
    import torch

    if n is None:
        raw = os.environ.get(THREADS_ENV, "")
        try:
            n = int(raw) if raw.strip() else DEFAULT_TORCH_THREADS
        except ValueError:
            raise ValueError(f"{THREADS_ENV} = {raw!r} is invalid; allowed: an integer >= 1") from None
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"torch threads = {n!r} is invalid; allowed: an integer >= 1")
    torch.set_num_threads(int(n))
    return torch.get_num_threads()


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
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"VecScaleReward.scale = {scale!r} is invalid; allowed: a real number in (0, inf)")
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rew, done, info = self.venv.step_wait()
        return obs, (rew * self.scale).astype(np.float32), done, info


def obs_norm(vn):
    """The frozen observation statistics of a ``VecNormalize`` as JSON (``final.json``'s ``obs_norm``:
    ``agents.NormalizedObservations``' arguments)."""
    return {"mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(), "epsilon": float(vn.epsilon),
            "clip_obs": float(vn.clip_obs)}
