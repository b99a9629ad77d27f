"""The options of :class:`~tissue_env.envs.vector_env.TherapyVectorEnv`, its seeds and its reset masks,
checked before any env moves or any worker starts: a bad one is a ``ValueError`` naming it and what is
allowed, and the vector env stays usable."""
from __future__ import annotations

import platform

import numpy as np
from gymnasium.vector import AutoresetMode

from tissue_env._checks import invalid

from .._checks import integer
from . import transport
from .config import TherapyConfig
from .lanes import usable_cpus
from .therapy_env import _is_seed

BACKENDS = ("processes", "threads")
VECTOR_OPTIONS = ("num_envs", "config", "preset", "render_mode", "max_episode_steps", "workers", "backend", "spin",
                  "context", "timeout", "channel", "autoreset_mode")


def check_options(num_envs, config, overrides, autoreset_mode, workers, backend, channel, render_mode, spin,
                  timeout):
    """Check the vector env's own options (and that ``overrides`` name TherapyConfig fields).

    :param num_envs: the number of envs (an integer >= 1).
    :param config: the given TherapyConfig, or None (a preset, which also takes ``fidelity``).
    :param overrides: the remaining keyword arguments: TherapyConfig fields.
    :param autoreset_mode: an ``AutoresetMode`` or its value.
    :param workers: the lanes (None: one per usable CPU, at most ``num_envs``).
    :param backend: one of :data:`BACKENDS`.
    :param channel: None, ``"shm"`` (x86 only) or ``"pipe"``.
    :param render_mode: None or ``"rgb_array"``.
    :param spin: seconds a waiting side polls before it sleeps, in [0, 1].
    :param timeout: None or seconds in (0, inf) a worker may take to answer.
    :returns: ``(autoreset_mode, workers, spin, timeout)`` as the vector env keeps them.
    :raises ValueError: naming the first invalid option and what is allowed.
    """
    # a preset also takes its fidelity level (presets.preset); a given config already has one
    known = set(TherapyConfig.__dataclass_fields__) | ({"fidelity"} if config is None else set())
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"TherapyVectorEnv: unknown option(s) {unknown}; allowed: the vector env's own "
                         f"{list(VECTOR_OPTIONS)}, 'fidelity' with a preset, or TherapyConfig fields "
                         f"{sorted(TherapyConfig.__dataclass_fields__)}")
    try:
        autoreset_mode = AutoresetMode(autoreset_mode)
    except ValueError:
        raise invalid('autoreset_mode', autoreset_mode,
                      f'an AutoresetMode or its value {[m.value for m in AutoresetMode]}') from None
    num_envs = integer("num_envs", num_envs, 1)
    if workers is None:
        workers = min(num_envs, usable_cpus())
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= num_envs:
        raise invalid("workers", workers, f"an integer in 1..num_envs = {num_envs}")
    if backend not in BACKENDS:
        raise invalid("backend", backend, f"{BACKENDS}")
    if channel not in (None, "shm", "pipe"):
        raise invalid('channel', channel, "None (shared memory on x86, else a pipe), 'shm' or 'pipe'")
    if channel == "shm" and not transport.SHARED_MEMORY:
        raise ValueError(f"channel = 'shm' needs x86 (its stores stay in order); this machine is "
                         f"{platform.machine()}: allowed: None or 'pipe'")
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode = {render_mode!r} is invalid for a vector env; allowed: None or "
                         f"'rgb_array' (render() returns one frame per env)")
    spin = float(spin)
    if not (np.isfinite(spin) and 0 <= spin <= 1):
        raise invalid("spin", spin, "[0, 1] seconds")
    if timeout is not None:
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not (
                np.isfinite(timeout) and timeout > 0):
            raise invalid("timeout", timeout, "None (no limit) or seconds in (0, inf)")
        timeout = float(timeout)
    return autoreset_mode, workers, spin, timeout


def check_seeds(seed, n, where="seed"):
    """``reset``'s ``seed`` as one seed (or None) per env, checked before any lane gets work: a bad seed is
    a ValueError naming it and what is allowed, and the vector env stays usable.

    :param seed: None, an integer >= 0 (env i gets ``seed + i``), or one entry (None or an integer >= 0) per env.
    :param n: the number of envs.
    :param where: the argument's name in the messages.
    :returns: one seed (an int, or None) per env.
    :raises ValueError: for a seed of another kind, or a list of another length.
    """
    allowed = (f"None, an integer >= 0 (env i gets seed + i), or a list of {n} entries, each None or an "
               f"integer >= 0 (one per env)")
    if seed is None:
        return [None] * n
    if _is_seed(seed):
        return [int(seed) + i for i in range(n)]
    if isinstance(seed, (str, bytes, dict)) or not isinstance(seed, (list, tuple, np.ndarray)) or (
            isinstance(seed, np.ndarray) and seed.ndim != 1):
        raise invalid(where, seed, allowed, width=80)
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"{where}: {len(seeds)} seeds for {n} envs ({seed!r:.80}); allowed: {allowed}")
    for i, s in enumerate(seeds):
        if s is not None and not _is_seed(s):
            raise invalid(f'{where}[{i}]', s, allowed, width=80)
    return [None if s is None else int(s) for s in seeds]


def check_reset_mask(mask, n):
    """``options["reset_mask"]`` checked as Gymnasium's vector envs check it.

    :param mask: a numpy bool array of shape ``(n,)`` with at least one True entry.
    :param n: the number of envs.
    :returns: the mask as a list of bools.
    :raises ValueError: for another type, dtype or shape, or a mask without a True entry.
    """
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
        raise invalid("options['reset_mask']", mask, f'a numpy bool array of shape ({n},)')
    if not mask.any():
        raise ValueError("options['reset_mask'] has no True entry; allowed: at least one env to reset")
    return mask.tolist()
