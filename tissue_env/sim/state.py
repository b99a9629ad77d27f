"""The simulator's arrays, declared once.

A :class:`~tissue_env.sim.tissue.Tissue` holds its state in preallocated
arrays of a capacity ``cap`` (cells; triangles: ``2 cap``) of which the first
``n`` (``2 n``) rows are in use.  Every array is declared here, once, with its
rows, trailing shape, dtype and meaning:

* :data:`STATE`: what defines the tissue (saved by ``Tissue.save``, copied,
  snapshotted before a step call and restored when it is undone);
* :data:`GEOMETRY`: what is computed from the state (Voronoi geometry, forces,
  the step's saved positions): sized with the state, never saved;
* :data:`SCRATCH`: the kernels' work lists, of their own sizes, re-created
  empty when the capacity changes.

Adding a per-cell field is one line in :data:`STATE` (plus its check in
:mod:`.savefile`, and the kernels that read it): allocation, growth, snapshot,
restore, copy and save/load loop over these tables.  The Tissue keeps each
array as the attribute ``_<name>``.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .codes import N_COUNTS
from .parallel import NCHUNK

CELL, TRI = "cell", "tri"   # rows: cap, 2 cap

# name: (rows, trailing shape, dtype, meaning)
STATE = {
    "pos": (CELL, (2,), np.float64, "cell centres, unwrapped (brought into the box every WRAP_EVERY steps)"),
    "pol": (CELL, (2,), np.float64, "unit polarity vectors (cos theta, sin theta)"),
    "ctype": (CELL, (), np.int32, "cell type index into the parameter table"),
    "tri": (TRI, (3,), np.int32, "Delaunay triangles: corner cells, counter-clockwise"),
    "off": (TRI, (3, 2), np.int8, "periodic image of each corner (in box lengths) relative to the stored position"),
    "adj": (TRI, (3,), np.int32, "the corner (3 t' + j') facing corner j of triangle t across its opposite edge"),
    "cc": (CELL, (), np.int32, "one corner (3 t + k) at each cell: where its ring of triangles starts"),
}
GEOMETRY = {
    "dvec": (TRI, (3, 2), np.float64, "circumcentre (Voronoi vertex) of each triangle minus each of its corners"),
    "evec": (TRI, (3, 2), np.float64, "dual Voronoi edge vector across each triangle edge"),
    "il": (TRI, (3,), np.float64, "inverse length of that Voronoi edge"),
    "area": (CELL, (), np.float64, "Voronoi cell area"),
    "perim": (CELL, (), np.float64, "Voronoi cell perimeter"),
    "ka": (CELL, (), np.float64, "dE/da = K (a - a0)"),
    "gp": (CELL, (), np.float64, "dE/dp = gamma (p - p0)"),
    "force": (CELL, (2,), np.float64, "F = -dE/dr"),
    "shift": (CELL, (2,), np.int64, "box lengths a wrap moved each cell by (triangulation.wrap)"),
    "pos_prev": (CELL, (2,), np.float64, "positions at the start of the step (undo of a refined step)"),
    "pos_euler": (CELL, (2,), np.float64, "positions after the plain Euler move (fallback of a refined step)"),
}
RING_MAX = 64   # corners of the largest ring a removal handles
# name: (size from cap, dtype, meaning)
SCRATCH = {
    "stack": (lambda cap: 6 * cap + 64, np.int32, "corner ids of edges awaiting a Delaunay test (Lawson)"),
    "touched": (lambda cap: 4 * cap + 64, np.int32, "triangles flipped by the last repair (circumcentres to redo)"),
    "counts": (lambda cap: N_COUNTS, np.int64, "counters the kernels report through (codes.C_*)"),
    "ringbuf": (lambda cap: RING_MAX, np.int32, "the ring of a cell being removed"),
}


# Work arrays only some steps need, made when first needed and again when the capacity changes
# (state.lazy): group -> name -> (shape from cap, dtype, meaning)
LAZY = {
    "parallel": {
        "flags": (lambda cap: (2 * cap,), np.int32, "per-triangle flags of the threaded passes"),
        "abuf": (lambda cap: (NCHUNK, cap), np.float64, "per-chunk area sums (threaded edge pass)"),
        "pbuf": (lambda cap: (NCHUNK, cap), np.float64, "per-chunk perimeter sums"),
        "fbuf": (lambda cap: (NCHUNK, cap, 2), np.float64, "per-chunk force sums (threaded force pass)"),
    },
    "growth": {
        "rb": (lambda cap: (cap,), np.float64, "birth rate per cell"),
        "rd": (lambda cap: (cap,), np.float64, "death rate per cell"),
        "vrb": (lambda cap: (cap + cap // 8 + 16,), np.float64, "the exact sampler's working birth rates"),
        "vrd": (lambda cap: (cap + cap // 8 + 16,), np.float64, "the exact sampler's working death rates"),
        "ev_kind": (lambda cap: (cap // 8 + 16,), np.int32, "a step's events: +1 birth, -1 death"),
        "ev_cell": (lambda cap: (cap // 8 + 16,), np.int32, "the cell of each event"),
        "dead": (lambda cap: (cap // 8 + 16,), np.int32, "the cells a step's deaths remove"),
    },
}


def lazy(obj, group: str) -> None:
    """Make ``LAZY[group]``'s arrays on ``obj`` for its current capacity, unless already made for it."""
    if obj._lazy_caps.get(group) != obj._cap:
        for name, (shape, dtype, _) in LAZY[group].items():
            setattr(obj, "_" + name, np.zeros(shape(obj._cap), dtype=dtype))
        obj._lazy_caps[group] = obj._cap


# The records the compiled step loop takes (dynamics.run_steps): one named tuple per table, fields in table order
# (numba passes a named tuple of arrays as one argument and reads its fields by name, at no cost).
StateRecord = namedtuple("StateRecord", tuple(STATE))
GeometryRecord = namedtuple("GeometryRecord", tuple(GEOMETRY))
ScratchRecord = namedtuple("ScratchRecord", tuple(SCRATCH))


def records(obj):
    """``obj``'s arrays as the kernels' records ``(StateRecord, GeometryRecord, ScratchRecord)`` (views: the kernels
    write into ``obj``'s arrays)."""
    return (StateRecord(*(getattr(obj, "_" + k) for k in STATE)),
            GeometryRecord(*(getattr(obj, "_" + k) for k in GEOMETRY)),
            ScratchRecord(*(getattr(obj, "_" + k) for k in SCRATCH)))


def rows(kind: str, n: int) -> int:
    return n if kind == CELL else 2 * n


def alloc(obj, cap: int) -> None:
    """Give ``obj`` arrays of capacity ``cap``, keeping the rows in use of the ones it had."""
    old = getattr(obj, "_pos", None) is not None
    obj._cap = cap
    for name, (kind, tail, dtype, _) in (STATE | GEOMETRY).items():
        new = np.zeros((rows(kind, cap),) + tail, dtype=dtype)
        if old:
            cur = getattr(obj, "_" + name)
            m = min(len(cur), len(new))
            new[:m] = cur[:m]
        setattr(obj, "_" + name, new)
    for name, (size, dtype, _) in SCRATCH.items():
        setattr(obj, "_" + name, np.zeros(size(cap), dtype=dtype))
    obj._records = records(obj)   # views of the arrays just made: valid until the next alloc


def arrays(obj, n: int) -> dict:
    """Copies of the state's rows in use: {name: array}."""
    r = {CELL: n, TRI: 2 * n}
    return {name: a[: r[spec[0]]].copy() for (name, spec), a in zip(STATE.items(), obj._records[0])}


def put(obj, a: dict) -> None:
    """Write state arrays (as :func:`arrays` gives them) into ``obj``'s arrays (capacity must suffice)."""
    n = len(a["pos"])
    for name, (kind, *_) in STATE.items():
        getattr(obj, "_" + name)[: rows(kind, n)] = a[name]
