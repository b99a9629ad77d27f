"""Counter-based random numbers for the compiled step loop.

Every normal deviate is a pure function of ``(key, step, index)``: a
splitmix64-style finalizer hashes the counter, the two 32-bit halves feed a
Box-Muller transform.  So a run is bitwise reproducible for a seed, does not
depend on the number of threads, and its RNG "state" is two integers (the key
and the global step counter), which makes ``save``/``load`` exact.
"""
import math

import numpy as np

from ._jit import njit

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


@njit(inline="always", error_model="numpy")
def mix64(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always", error_model="numpy")
def hash3(key, step, index):
    z = mix64(np.uint64(key) + np.uint64(step) * _GOLDEN)
    return mix64(z ^ (np.uint64(index) * _K2 + _GOLDEN))


@njit(inline="always", error_model="numpy")
def normal_pair(key, step, index):
    """Two independent standard normals for counter ``(key, step, index)``.

    Marsaglia's polar method (no trigonometry): attempt ``a`` hashes
    ``(key, step, 8 index + a)`` into a point of the square, accepted inside
    the unit disk (probability pi/4); after 8 rejections (p ~ 5e-6) the
    last hash goes through Box-Muller instead.  Deterministic either way.
    """
    base = np.uint64(index) * np.uint64(8)
    for a in range(8):
        h = hash3(key, step, base + np.uint64(a))
        x = float(h >> _S32) * (2.0 * _INV32) - 1.0
        y = float(h & _MASK32) * (2.0 * _INV32) - 1.0
        s = x * x + y * y
        if 0.0 < s < 1.0:
            f = math.sqrt(-2.0 * math.log(s) / s)
            return x * f, y * f
    u1 = (float(h >> _S32) + 0.5) * _INV32
    u2 = float(h & _MASK32) * _INV32
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(_TWO_PI * u2), r * math.sin(_TWO_PI * u2)


@njit(inline="always", error_model="numpy")
def sincos_small(d):
    """(sin d, cos d): Taylor polynomials to 1 ulp for |d| <= 1, libm beyond."""
    if d > 1.0 or d < -1.0:
        return math.sin(d), math.cos(d)
    x = d * d
    s = d * (1.0 + x * (-1.0 / 6 + x * (1.0 / 120 + x * (-1.0 / 5040 + x * (1.0 / 362880 + x * (
        -1.0 / 39916800 + x * (1.0 / 6227020800 + x * (-1.0 / 1307674368000 + x * (1.0 / 355687428096000)))))))))
    c = 1.0 + x * (-0.5 + x * (1.0 / 24 + x * (-1.0 / 720 + x * (1.0 / 40320 + x * (-1.0 / 3628800 + x * (
        1.0 / 479001600 + x * (-1.0 / 87178291200 + x * (1.0 / 20922789888000 + x * (
            -1.0 / 6402373705728000)))))))))
    return s, c


@njit(inline="always", error_model="numpy")
def rotate(pol, i, d):
    """Turn the unit polarity vector pol[i] by the angle d."""
    s, c = sincos_small(d)
    x = pol[i, 0]
    y = pol[i, 1]
    pol[i, 0] = c * x - s * y
    pol[i, 1] = s * x + c * y


def key_from_seed(seed) -> int:
    """A 64-bit stream key from any seed numpy's SeedSequence accepts."""
    ss = np.random.SeedSequence(seed)
    return int(ss.generate_state(1, np.uint64)[0])
