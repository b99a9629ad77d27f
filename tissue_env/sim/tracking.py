"""The tracked repair (kinetic Delaunay): a move that inverted a triangle of the kept triangulation, so that
flips at its end alone cannot repair it, is repaired by flips at checkpoints along its straight lines
(:func:`tracked_repair`), each placed before the first inversion (:func:`inversion_time`).  Run by
:mod:`.rescue` for an Euler move or a substep; the move itself is not changed.
"""
import math

import numpy as np

from ._jit import njit
from .codes import C_REASON, NEED_REBUILD, OK, R_INVERTED
from .repair import ensure_delaunay

MAX_TRACK = 64       # checkpoints of one tracked repair (beyond: the refined step, as before)
TRACK_SAFETY = 0.5   # a checkpoint goes this fraction of the way to the first triangle inversion


@njit(inline="always", error_model="numpy")
def copy_rows(dst, src, n):
    """Copy the first ``n`` rows of an (m, 2) array into another, element by element.

    :param dst: the (m, 2) array written.
    :param src: the (m, 2) array read.
    :param n: the rows copied."""
    for v in range(n):
        dst[v, 0] = src[v, 0]
        dst[v, 1] = src[v, 1]


@njit(inline="always", error_model="numpy")
def _along(pos, prev, vel, f, n):
    """Place the cells a fraction ``f`` of the way along their straight move: ``pos = prev + f vel``.

    :param pos: the positions written.
    :param prev: the positions at the move's start.
    :param vel: the move (end minus start).
    :param f: the fraction of the move.
    :param n: the cells in use."""
    for v in range(n):
        pos[v, 0] = prev[v, 0] + f * vel[v, 0]
        pos[v, 1] = prev[v, 1] + f * vel[v, 1]


@njit(error_model="numpy", nogil=True)
def inversion_time(pos, tri, off, ntri, Lx, Ly, vel):
    """Smallest tau > 0 at which some triangle of the kept triangulation, its corners moving by tau * vel,
    has zero signed area (inf if none).  The move is linear in tau, so its doubled area is the quadratic
    a0 + a1 tau + a2 tau^2 exactly (a0 > 0 for a valid triangulation).

    :param pos: the cells' positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' periodic image offsets.
    :param ntri: the triangles in use.
    :param Lx: the box's width.
    :param Ly: the box's height.
    :param vel: the cells' velocities, (n, 2).
    :returns: the first inversion time, or inf."""
    tmin = np.inf
    for t in range(ntri):
        a = tri[t, 0]
        b = tri[t, 1]
        c = tri[t, 2]
        bx = pos[b, 0] + (off[t, 1, 0] - off[t, 0, 0]) * Lx - pos[a, 0]
        by = pos[b, 1] + (off[t, 1, 1] - off[t, 0, 1]) * Ly - pos[a, 1]
        cx = pos[c, 0] + (off[t, 2, 0] - off[t, 0, 0]) * Lx - pos[a, 0]
        cy = pos[c, 1] + (off[t, 2, 1] - off[t, 0, 1]) * Ly - pos[a, 1]
        ubx = vel[b, 0] - vel[a, 0]
        uby = vel[b, 1] - vel[a, 1]
        ucx = vel[c, 0] - vel[a, 0]
        ucy = vel[c, 1] - vel[a, 1]
        a0 = bx * cy - by * cx
        a1 = bx * ucy - by * ucx + ubx * cy - uby * cx
        a2 = ubx * ucy - uby * ucx
        r = np.inf
        if a2 == 0.0:
            if a1 < 0.0:
                r = -a0 / a1
        else:
            disc = a1 * a1 - 4.0 * a2 * a0
            if disc >= 0.0:
                q = -0.5 * (a1 + math.copysign(math.sqrt(disc), a1))
                r1 = q / a2
                r2 = a0 / q if q != 0.0 else np.inf
                if r1 > 0.0:
                    r = r1
                if r2 > 0.0 and r2 < r:
                    r = r2
        if r < tmin:
            tmin = r
    return tmin


@njit(error_model="numpy", nogil=True)
def tracked_repair(state, geom, work, n, Lx, Ly, max_flips, par, prev, end, vel):
    """Delaunay repair of a move from ``prev`` to ``end`` (the kept triangulation Delaunay at ``prev``) that
    inverted a triangle, so that flips at ``end`` alone cannot repair it.  The cells are taken along the
    straight lines of the move and the triangulation is repaired by flips at checkpoints, each placed
    ``TRACK_SAFETY`` of the way to the first inversion of the current triangulation (:func:`inversion_time`,
    exact for linear motion; a checkpoint that still inverts, by round-off, is halved), the last one at
    ``end`` exactly.  The move itself is not changed: no force is recomputed, the step is the same Euler
    step, only its repair follows the path (kinetic Delaunay).

    :param state: the StateRecord;
    :param geom: the GeometryRecord;
    :param work: the ScratchRecord.
    :param n: the cells in use.
    :param Lx: the box's width.
    :param Ly: its height.
    :param max_flips: the step's flip budget.
    :param par: None or the threaded buffers.
    :param prev: the positions at the move's start.
    :param end: the positions at its end.
    :param vel: an (n, 2) buffer (overwritten with the move).
    :returns: OK with the positions at ``end`` and fresh circumcentres; or the repair's status (its reason in
        counts[C_REASON]; R_INVERTED after ``MAX_TRACK`` checkpoints), the positions at the last good
        checkpoint and the triangulation valid there."""
    pos, tri, off, counts = state.pos, state.tri, state.off, work.counts
    ntri = 2 * n
    for v in range(n):
        vel[v, 0] = end[v, 0] - prev[v, 0]
        vel[v, 1] = end[v, 1] - prev[v, 1]
    copy_rows(pos, prev, n)
    s = 0.0
    h = 1.0
    for _ in range(MAX_TRACK):
        rem = 1.0 - s
        if h >= rem:  # a fresh leg: up to the checkpoint before the first inversion, or to the end
            tau = inversion_time(pos, tri, off, ntri, Lx, Ly, vel)
            h = rem if tau > rem else TRACK_SAFETY * tau
        final = not h < rem
        if final:
            copy_rows(pos, end, n)
        else:
            _along(pos, prev, vel, s + h, n)
        st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
        if st == OK:
            if final:
                return OK
            s += h
            h = 1.0  # next checkpoint from the first inversion of the repaired triangulation
        elif counts[C_REASON] != R_INVERTED:
            return st
        else:  # round-off near a degenerate triangle: a shorter leg from the last good checkpoint
            h = 0.5 * min(h, rem)
            _along(pos, prev, vel, s, n)
    counts[C_REASON] = R_INVERTED
    return NEED_REBUILD
