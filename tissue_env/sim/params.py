"""Per-type cell parameters.

A :class:`CellType` is a frozen, validated dataclass.  Its fields follow the
paper's dimensionless model (lengths in units of ``L / sqrt(N0)``):

energy of one cell  ``K/2 (a - a0)^2 + gamma/2 (p - p0)^2``

Energy convention: this project (and the paper's text) writes the 1/2.  cellGPU
and Bi et al. (PRX 2016) write ``KA (A - A0)^2 + KP (P - P0)^2`` with no 1/2, so
cellGPU's ``KA = 1`` is ``K = 2`` here (and ``KP = 1`` is ``gamma = 2``).

The growth fields (``lam``, ``r0``, ``beta``) are validated here and used by the
growth layer; the mechanics ignores them.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, fields

import numpy as np

# Column order of the packed per-type table handed to the kernels.
FIELDS = ("K", "a0", "gamma", "p0", "v0", "Dr", "lam", "r0", "beta")
COL = {name: i for i, name in enumerate(FIELDS)}

# (lower bound, lower bound inclusive?) for each field; every field must be finite.
_RANGES = {
    "K": (0.0, True),
    "a0": (0.0, False),
    "gamma": (0.0, True),
    "p0": (0.0, False),
    "v0": (0.0, True),
    "Dr": (0.0, True),
    "lam": (0.0, True),
    "r0": (0.0, True),
    "beta": (-math.inf, False),
}


# every field's magnitude is at most this: the energy K/2 (a - a0)^2 + gamma/2 (p - p0)^2 and its forces stay
# finite in float64 (a0 = 1e300 gave an infinite energy and NaN forces: tests/test_fuzz.py)
MAX_MAGNITUDE = 1e15


def describe_range(name: str) -> str:
    lo, inclusive = _RANGES[name]
    if lo == -math.inf:
        return f"[-{MAX_MAGNITUDE:g}, {MAX_MAGNITUDE:g}]"
    return f"{'[' if inclusive else '('}{lo:g}, {MAX_MAGNITUDE:g}]"


def check_field(owner: str, name: str, value: object) -> float:
    """Return ``value`` as float or raise ``ValueError`` naming field, value and range."""
    if type(value) is float:   # the common case (every CellType the envs build each step): no conversion
        v = value
    else:
        if isinstance(value, (bool, np.bool_, str, bytes, complex, np.complexfloating)):
            raise ValueError(f"{owner}.{name} = {value!r} is not a real number; allowed: {describe_range(name)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{owner}.{name} = {value!r} is not a number; allowed: {describe_range(name)}") from None
    lo, inclusive = _RANGES[name]
    # NaN fails the first comparison, +-inf the magnitude bound
    ok = (v >= lo if inclusive else v > lo) and abs(v) <= MAX_MAGNITUDE
    if not ok:
        raise ValueError(f"{owner}.{name} = {value!r} is out of range; allowed: {describe_range(name)}")
    return v


@dataclass(frozen=True)
class CellType:
    """Mechanical (and growth) parameters shared by all cells of one type.

    Defaults are the paper's resident: ``a0 = 1, K = 1, gamma = 1, v0 = 0.05,
    Dr = 1, lam = 1, r0 = 0, beta = 0``; ``p0 = 3.8`` sits at the rigidity
    transition (paper presets: solid-like 3.3, liquid-like 4.0).

    :param a0: preferred area (> 0).
    :param p0: preferred perimeter, i.e. the target shape index (> 0).
    :param K: area stiffness (>= 0).
    :param gamma: perimeter stiffness (>= 0).
    :param v0: self-propulsion speed (>= 0).
    :param Dr: rotational diffusion of the polarity (>= 0).
    :param lam: growth-rate coupling (>= 0).
    :param r0: basal birth and death rate (>= 0).
    :param beta: weight of the perimeter term in the area law's x (any finite number).
    :raises ValueError: a parameter outside its range (every magnitude at most ``MAX_MAGNITUDE``), naming it.
    """

    a0: float = 1.0
    p0: float = 3.8
    K: float = 1.0
    gamma: float = 1.0
    v0: float = 0.05
    Dr: float = 1.0
    lam: float = 1.0
    r0: float = 0.0
    beta: float = 0.0

    def __post_init__(self) -> None:
        for name in _DECLARED:   # the declaration order: the first bad field is the one named
            object.__setattr__(self, name, check_field("CellType", name, getattr(self, name)))

    def replace(self, **changes: float) -> CellType:
        """A copy with some parameters changed (checked as at construction).

        :param changes: parameter names and their new values.
        :returns: the new CellType.
        :raises ValueError: an unknown name or a value outside its range.
        """
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise ValueError(f"CellType has no parameter(s) {sorted(unknown)}; known: {list(FIELDS)}")
        new = object.__new__(CellType)   # what CellType(**fields) makes, each field set once (envs: every step)
        for name in _DECLARED:
            object.__setattr__(new, name, check_field("CellType", name, changes.get(name, getattr(self, name))))
        return new

    def as_dict(self) -> dict[str, float]:
        return {f: float(getattr(self, f)) for f in FIELDS}

    def as_row(self) -> np.ndarray:
        return np.array([getattr(self, f) for f in FIELDS], dtype=np.float64)


_DECLARED = tuple(f.name for f in fields(CellType))


def pack_types(types: Iterable[CellType]) -> np.ndarray:
    """Contiguous ``(n_types, len(FIELDS))`` float64 table for the kernels."""
    types = list(types)
    if not types:
        raise ValueError("types must hold at least one CellType")
    for i, t in enumerate(types):
        if not isinstance(t, CellType):
            raise ValueError(f"types[{i}] = {t!r} is not a CellType")
    return np.array([[getattr(t, f) for f in FIELDS] for t in types], dtype=np.float64)   # C-contiguous
