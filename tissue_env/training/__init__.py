"""The training baselines (the ``rl`` extra): what every training path
shares, and the trainers as modules that run themselves.

- :mod:`tissue_env.training.zoo`: the benchmark's runs, resumable
  (``python -m tissue_env.training.zoo``); :mod:`~tissue_env.training.tune`:
  the hyper-parameter search on validation patients;
  :mod:`~tissue_env.training.rlzoo`: RL Zoo's files of the same settings;
  :mod:`~tissue_env.training.sb3`: one SB3 run;
  :mod:`~tissue_env.training.multiagent`: self-play on the PettingZoo env
  with SuperSuit, and the wrappers that make SuperSuit's vector env safe for
  SB3; :mod:`~tissue_env.training.rllib`: PPO with RLlib (the ``ray`` extra).
- Here: :func:`torch_threads` (and :func:`obs_norm`), which need torch
  only, so that the offline track (the ``offline`` extra, no SB3) shares
  them; the SB3 callbacks and wrappers (:class:`TorchThreads`,
  :class:`ScaleTrainingReward`, :class:`VecScaleReward`) live in
  :mod:`tissue_env.training.callbacks` and are importable from here too.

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

import os

import numpy as np

from tissue_env._checks import invalid

DEFAULT_TORCH_THREADS = 1
THREADS_ENV = "TISSUE_TORCH_THREADS"


def torch_threads(n=None) -> int:
    """Set torch's intra-op thread count: ``n``, else ``$TISSUE_TORCH_THREADS``,
    else :data:`DEFAULT_TORCH_THREADS`.

    :param n: the count (an integer >= 1), or None.
    :returns: the count torch now uses.
    :raises ValueError: ``n`` or the environment variable is not an integer >= 1.
    """
    import torch

    if n is None:
        raw = os.environ.get(THREADS_ENV, "")
        try:
            n = int(raw) if raw.strip() else DEFAULT_TORCH_THREADS
        except ValueError:
            raise invalid(f"{THREADS_ENV}", raw, "an integer >= 1") from None
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise invalid("torch threads", n, "an integer >= 1")
    torch.set_num_threads(int(n))
    return torch.get_num_threads()


def obs_norm(vn):
    """The frozen observation statistics of a ``VecNormalize`` as JSON.

    :param vn: an SB3 ``VecNormalize`` (anything with ``obs_rms``, ``epsilon`` and ``clip_obs``).
    :returns: ``{"mean", "var", "epsilon", "clip_obs"}`` as lists and floats (``final.json``'s ``obs_norm``,
        ``agents.NormalizedObservations``' arguments).
    """
    return {"mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(), "epsilon": float(vn.epsilon),
            "clip_obs": float(vn.clip_obs)}


_SB3 = ("TorchThreads", "ScaleTrainingReward", "VecScaleReward")


def __getattr__(name):  # the SB3 pieces on first use: importing this package needs torch only
    if name in _SB3:
        from . import callbacks

        return getattr(callbacks, name)
    raise AttributeError(f"module 'tissue_env.training' has no attribute {name!r}")
