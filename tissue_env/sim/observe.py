"""Observables of a :class:`~tissue_env.sim.tissue.Tissue` beyond its geometry arrays: the triangulation as
the user sees it, pressures, growth rates, neighbour rings and Voronoi polygons (the Tissue's methods of the
same names call these; each brings the geometry up to date first)."""
from __future__ import annotations

import numpy as np

from . import edits
from .errors import SimulationError
from .growth import LAWS
from .growth import rates as grates
from .params import COL
from .state import RING_MAX


def triangles(t):
    """Tissue.triangles."""
    t._geometry()
    n = t._n
    wrapped = t.positions
    shift = np.rint((t._pos[:n] - wrapped) / t.box).astype(np.int32)
    tri = t._tri[: 2 * n].copy()
    return tri, t._off[: 2 * n] + shift[tri]


def pressures(t):
    """Tissue.pressures."""
    t._geometry()
    tab = t._table[t._ctype[: t._n]]
    a = t._area[: t._n]
    p = t._perim[: t._n]
    return (-tab[:, COL["K"]] * (a - tab[:, COL["a0"]])
            - tab[:, COL["gamma"]] * p * (p - tab[:, COL["p0"]]) / (2 * a))


def rates(t, g):
    """Tissue.rates under growth ``g``."""
    if g is None:
        raise ValueError("rates: the tissue has no growth; pass growth=Growth(...)")
    t._geometry()
    n = t._n
    rb = np.empty(n)
    rd = np.empty(n)
    grates(n, t._ctype, t._table, t._area, t._perim, LAWS[g.law], g.P_h, rb, rd)
    return rb, rd


def rings(t):
    """Corner ids around every cell (a ring buffer that grows: a cell may have any number of neighbours)."""
    buf = np.zeros(RING_MAX, dtype=np.int32)
    out = []
    for v in range(t._n):
        while True:
            m = edits.ring(v, t._cc, t._adj, t._tri, buf)
            if m >= 0:
                break
            if len(buf) >= 6 * t._n:
                raise SimulationError(f"cell {v}: its ring of triangles does not close (corrupt triangulation)",
                                      cell=v, bound="closed rings", kind="rebuild")
            buf = np.zeros(min(2 * len(buf), 6 * t._n), dtype=np.int32)
        out.append(buf[:m].copy())
    return out


def neighbors(t):
    """Tissue.neighbors."""
    t._geometry()
    return [t._tri[c // 3, (c % 3 + 1) % 3].astype(np.int64) for c in rings(t)]


def polygons(t):
    """Tissue.polygons."""
    t._geometry()
    pos = t.positions
    return [pos[v] + t._dvec[c // 3, c % 3] for v, c in enumerate(rings(t))]
