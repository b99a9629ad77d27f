"""Gymnasium wrappers the benchmark's training uses, as named classes (they
pickle, so ``SubprocVecEnv`` and RL Zoo's ``env_wrapper`` can use them).

- :class:`ScaleReward`: every reward times ``scale`` (the benchmark trains at
  0.1: episode returns of O(100), with single-step failure charges up to
  ~-144, become O(10) for the value networks; the optimal policy is unchanged
  and evaluation always reports the unscaled return).

The patients of a training run are an env option, not a wrapper:
``gym.make(id, patients="train")`` (see :mod:`.patients`), so that they
reach the native vector env's worker processes too.
"""
from __future__ import annotations

import math

import gymnasium as gym

from tissue_env._checks import invalid


class ScaleReward(gym.RewardWrapper):
    """Rewards times ``scale`` (a finite number > 0)."""

    def __init__(self, env, scale=0.1):
        super().__init__(env)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
            raise invalid("ScaleReward.scale", scale, "a real number in (0, inf)")
        self.scale = float(scale)

    def reward(self, reward):
        return self.scale * reward
