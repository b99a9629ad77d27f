"""Counter-based random numbers for the compiled step loop.

Every normal deviate is a pure function of ``(key, step, index)``: a
splitmix64-style finalizer hashes the counter, the two 32-bit halves feed a
Box-Muller transform.  So a run is bitwise reproducible for a seed, does not
depend on the number of threads, and its RNG "state" is two integers (the key
and the global step counter), which makes ``save``/``load`` exact.
"""
import math

import numba as nb
import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_K2 = np.uint64(0xD1B54A32D192ED03)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S32 = np.uint64(32)
_MASK32 = np.uint64(0xFFFFFFFF)
_INV32 = 1.0 / 4294967296.0
_TWO_PI = 2.0 * math.pi


@nb.njit(cache=True, inline="always")
def mix64(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@nb.njit(cache=True, inline="always")
def hash3(key, step, index):
    z = mix64(np.uint64(key) + np.uint64(step) * _GOLDEN)
    return mix64(z ^ (np.uint64(index) * _K2 + _GOLDEN))


@nb.njit(cache=True, inline="always")
def normal_pair(key, step, index):
    """Two independent standard normals for counter ``(key, step, index)``."""
    h = hash3(key, step, index)
    u1 = (float(h >> _S32) + 0.5) * _INV32  # in (0, 1)
    u2 = float(h & _MASK32) * _INV32
    r = math.sqrt(-2.0 * math.log(u1))
    phi = _TWO_PI * u2
    return r * math.cos(phi), r * math.sin(phi)


@nb.njit(cache=True, inline="always")
def uniform(key, step, index):
    """One uniform in [0, 1) with 53 random bits."""
    h = hash3(key, step, index)
    return float(h >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def key_from_seed(seed) -> int:
    """A 64-bit stream key from any seed numpy's SeedSequence accepts."""
    ss = np.random.SeedSequence(seed)
    return int(ss.generate_state(1, np.uint64)[0])
