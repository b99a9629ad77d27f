"""Local edits of the kept triangulation: inserting and removing one cell.

Both keep the layout of :mod:`.triangulation` (``2 n`` triangles in use, the
cells and triangles in use packed at the front): an insertion locates the new
point by a walk, splits its triangle in three and restores Delaunay by Lawson
flips; a removal flips the cell's degree down to three, merges its triangles,
repairs locally and moves the last cell and triangles into the freed slots.
Divisions and deaths (growth.py) and ``Tissue.add_cell``/``remove_cell`` use
them; either returns NEED_REBUILD when it cannot finish locally, and the
caller rebuilds.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .codes import C_FLIPS, C_STEP_FLIPS, NEED_REBUILD, OK
from .construct import MIN_CELLS, MIN_SEPARATION
from .predicates import orient
from .triangulation import corner_xy, flip, lawson


@njit(error_model="numpy", nogil=True)
def ring(v, cc, adj, tri, out):
    """Corner ids around cell v, counter-clockwise; returns the count (-1 if broken)."""
    c0 = cc[v]
    t = c0 // 3
    k = c0 % 3
    cnt = 0
    maxc = out.shape[0]
    while True:
        if cnt >= maxc:
            return -1
        out[cnt] = 3 * t + k
        cnt += 1
        a = adj[t, (k + 1) % 3]
        t = a // 3
        k = (a % 3 + 1) % 3
        if 3 * t + k == c0:
            return cnt
        if tri[t, k] != v:
            return -1


@njit(error_model="numpy", nogil=True)
def locate(pos, tri, off, adj, t, qx, qy, Lx, Ly, max_walk):
    """Walk from triangle t to the triangle containing point q (given in t's
    frame).  Returns (t, qx, qy) with q in the found triangle's frame, or
    t = -1 when the walk fails or q lies on an edge."""
    for _ in range(max_walk):
        moved = False
        for j in range(3):
            j1 = (j + 1) % 3
            j2 = (j + 2) % 3
            ax, ay = corner_xy(pos, off, tri, t, j1, Lx, Ly)
            bx, by = corner_xy(pos, off, tri, t, j2, Lx, Ly)
            o = orient(ax, ay, bx, by, qx, qy)
            if o < 0.0:
                a = adj[t, j]
                n = a // 3
                m = a % 3
                m2 = (m + 2) % 3  # tri[n, m2] == tri[t, j1]
                qx += (off[n, m2, 0] - off[t, j1, 0]) * Lx
                qy += (off[n, m2, 1] - off[t, j1, 1]) * Ly
                t = n
                moved = True
                break
            if o == 0.0:
                return -1, qx, qy
        if not moved:
            return t, qx, qy
    return -1, qx, qy


@njit(inline="always", error_model="numpy")
def _write_fan(tri, off, t, t1, t2, p):
    """Split triangle ``t`` = (a, b, c) in three around cell ``p``: corners and image offsets of (a, b, p) in
    slot ``t``, (b, c, p) in ``t1`` and (c, a, p) in ``t2`` (``p`` in the frame of ``t``).

    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param t: the triangle split.
    :param t1: the first new slot.
    :param t2: the second.
    :param p: the new cell.
    :returns: ``(a, b, c)``, the corners of the triangle split."""
    a = tri[t, 0]
    b = tri[t, 1]
    c = tri[t, 2]
    oax = off[t, 0, 0]
    oay = off[t, 0, 1]
    obx = off[t, 1, 0]
    oby = off[t, 1, 1]
    ocx = off[t, 2, 0]
    ocy = off[t, 2, 1]
    tri[t, 2] = p
    off[t, 2, 0] = 0
    off[t, 2, 1] = 0
    tri[t1, 0] = b
    tri[t1, 1] = c
    tri[t1, 2] = p
    off[t1, 0, 0] = obx
    off[t1, 0, 1] = oby
    off[t1, 1, 0] = ocx
    off[t1, 1, 1] = ocy
    off[t1, 2, 0] = 0
    off[t1, 2, 1] = 0
    tri[t2, 0] = c
    tri[t2, 1] = a
    tri[t2, 2] = p
    off[t2, 0, 0] = ocx
    off[t2, 0, 1] = ocy
    off[t2, 1, 0] = oax
    off[t2, 1, 1] = oay
    off[t2, 2, 0] = 0
    off[t2, 2, 1] = 0
    return a, b, c


@njit(inline="always", error_model="numpy")
def _link_fan(adj, cc, t, t1, t2, p, a, b, c):
    """The adjacency of the three triangles :func:`_write_fan` made (with each other and with the split
    triangle's old neighbours), and a corner of each cell involved.

    :param adj: the triangles' neighbour corners.
    :param cc: a corner of every cell.
    :param t: the split triangle's slot.
    :param t1: the first new slot.
    :param t2: the second.
    :param p: the new cell.
    :param a: the split triangle's first corner.
    :param b: its second.
    :param c: its third."""
    na = adj[t, 0]
    nb = adj[t, 1]
    nc = adj[t, 2]
    adj[t, 0] = 3 * t1 + 1
    adj[t, 1] = 3 * t2 + 0
    adj[t, 2] = nc
    adj[t1, 0] = 3 * t2 + 1
    adj[t1, 1] = 3 * t + 0
    adj[t1, 2] = na
    adj[t2, 0] = 3 * t + 1
    adj[t2, 1] = 3 * t1 + 0
    adj[t2, 2] = nb
    adj[nc // 3, nc % 3] = 3 * t + 2
    adj[na // 3, na % 3] = 3 * t1 + 2
    adj[nb // 3, nb % 3] = 3 * t2 + 2
    cc[p] = 3 * t + 2
    cc[a] = 3 * t
    cc[b] = 3 * t1
    cc[c] = 3 * t2


@njit(error_model="numpy", nogil=True)
def insert(state, work, n, Lx, Ly, v_near, qx, qy, max_flips):
    """Insert a new cell with index ``n`` at ``pos[v_near] + (qx, qy)``.

    The caller has room for index ``n`` and triangles ``2n, 2n+1``.  The point is located by a walk from cell
    ``v_near`` (:func:`locate`), its triangle split in three (:func:`_write_fan`, :func:`_link_fan`), and
    Delaunay restored by Lawson flips on the split triangle's three old edges.

    :param state: the StateRecord of state.py.
    :param work: the ScratchRecord.
    :param n: the cells in use (the new cell's index).
    :param Lx: the box's width.
    :param Ly: its height.
    :param v_near: the cell the offset is from.
    :param qx: the offset's x.
    :param qy: its y.
    :param max_flips: the flip budget.
    :returns: OK or NEED_REBUILD."""
    pos, tri, off, adj, cc = state.pos, state.tri, state.off, state.adj, state.cc
    stack, touched, counts = work.stack, work.touched, work.counts
    c0 = cc[v_near]
    t = c0 // 3
    k = c0 % 3
    x = pos[v_near, 0] + off[t, k, 0] * Lx + qx
    y = pos[v_near, 1] + off[t, k, 1] * Ly + qy
    t, x, y = locate(pos, tri, off, adj, t, x, y, Lx, Ly, 4 * n + 16)
    if t < 0:
        return NEED_REBUILD
    p = n
    pos[p, 0] = x
    pos[p, 1] = y
    t1 = 2 * n
    t2 = t1 + 1
    a, b, c = _write_fan(tri, off, t, t1, t2, p)
    _link_fan(adj, cc, t, t1, t2, p, a, b, c)
    stack[0] = 3 * t + 2
    stack[1] = 3 * t1 + 2
    stack[2] = 3 * t2 + 2
    return lawson(pos, tri, off, adj, cc, Lx, Ly, stack, 3, touched, counts, max_flips)


@njit(error_model="numpy", nogil=True)
def _move_triangle(tri, off, adj, cc, src, dst):
    """Move triangle ``src`` into slot ``dst``, and point its neighbours and corners' cells at the new slot.

    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param src: the slot moved from.
    :param dst: the slot moved to."""
    for k in range(3):
        tri[dst, k] = tri[src, k]
        off[dst, k, 0] = off[src, k, 0]
        off[dst, k, 1] = off[src, k, 1]
        a = adj[src, k]
        adj[dst, k] = a
    for k in range(3):
        a = adj[dst, k]
        adj[a // 3, a % 3] = 3 * dst + k
        cc[tri[dst, k]] = 3 * dst + k


@njit(inline="always", error_model="numpy")
def _reduce_degree(pos, tri, off, adj, cc, v, Lx, Ly, ring_buf, counts):
    """Flip edges at cell ``v`` (the first flippable one of its ring each time, at most 64) until it has three
    neighbours; its ring of corners is then in ``ring_buf[:3]``.

    :param pos: the cells' positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param v: the cell.
    :param Lx: the box's width.
    :param Ly: its height.
    :param ring_buf: the ring buffer.
    :param counts: the counters (flips counted).
    :returns: OK, or NEED_REBUILD (a broken ring, no flippable edge, or still above degree 3)."""
    for _ in range(64):
        deg = ring(v, cc, adj, tri, ring_buf)
        if deg < 0:
            return NEED_REBUILD
        if deg <= 3:
            break
        done = False
        for i in range(deg):
            c = ring_buf[i]
            t = c // 3
            k = c % 3
            j = (k + 2) % 3  # edge (v, tri[t, k+1])
            if flip(pos, tri, off, adj, cc, t, j, Lx, Ly):
                counts[C_FLIPS] += 1
                counts[C_STEP_FLIPS] += 1
                done = True
                break
        if not done:
            return NEED_REBUILD
    if ring(v, cc, adj, tri, ring_buf) != 3:
        return NEED_REBUILD
    return OK


@njit(inline="always", error_model="numpy")
def _merge_three(tri, off, adj, cc, ring_buf):
    """Merge the three triangles around a cell of degree 3 (its ring in ``ring_buf[:3]``) into the first
    one's slot, (w1, w2, w3) in the frame of the first; the other two slots are marked dead (corner -1).

    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param ring_buf: the ring of the cell removed.
    :returns: ``(t0, t1, t2)``: the merged slot and the two freed ones; ``t0 = -1`` (nothing changed) when two
        of the three share an outer neighbour."""
    c0, c1, c2 = ring_buf[0], ring_buf[1], ring_buf[2]
    t0, k0, t1, k1, t2, k2 = c0 // 3, c0 % 3, c1 // 3, c1 % 3, c2 // 3, c2 % 3
    w1 = tri[t0, (k0 + 1) % 3]
    w2 = tri[t0, (k0 + 2) % 3]
    w3 = tri[t1, (k1 + 2) % 3]
    o1x = off[t0, (k0 + 1) % 3, 0]
    o1y = off[t0, (k0 + 1) % 3, 1]
    o2x = off[t0, (k0 + 2) % 3, 0]
    o2y = off[t0, (k0 + 2) % 3, 1]
    o3x = off[t1, (k1 + 2) % 3, 0] + off[t0, k0, 0] - off[t1, k1, 0]
    o3y = off[t1, (k1 + 2) % 3, 1] + off[t0, k0, 1] - off[t1, k1, 1]
    n0, n1, n2 = adj[t0, k0], adj[t1, k1], adj[t2, k2]
    if n0 // 3 == t1 or n0 // 3 == t2 or n1 // 3 == t0 or n1 // 3 == t2 or n2 // 3 == t0 or n2 // 3 == t1:
        return -1, t1, t2
    tri[t0, 0] = w1
    tri[t0, 1] = w2
    tri[t0, 2] = w3
    off[t0, 0, 0] = o1x
    off[t0, 0, 1] = o1y
    off[t0, 1, 0] = o2x
    off[t0, 1, 1] = o2y
    off[t0, 2, 0] = o3x
    off[t0, 2, 1] = o3y
    adj[t0, 0] = n1
    adj[t0, 1] = n2
    adj[t0, 2] = n0
    adj[n0 // 3, n0 % 3] = 3 * t0 + 2
    adj[n1 // 3, n1 % 3] = 3 * t0 + 0
    adj[n2 // 3, n2 % 3] = 3 * t0 + 1
    cc[w1] = 3 * t0
    cc[w2] = 3 * t0 + 1
    cc[w3] = 3 * t0 + 2
    # mark dead slots so later moves keep them out of the way
    tri[t1, 0] = -1
    tri[t2, 0] = -1
    return t0, t1, t2


@njit(inline="always", error_model="numpy")
def _repair_hole(pos, tri, off, adj, cc, Lx, Ly, work, t0, max_flips):
    """Delaunay repair around the merged triangle: Lawson flips from its edges and those of its three
    neighbours (made by the reduction flips).

    :param pos: the cells' positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param Lx: the box's width.
    :param Ly: its height.
    :param work: the ScratchRecord (stack, touched list, counters).
    :param t0: the merged triangle.
    :param max_flips: the flip budget.
    :returns: the Lawson pass's status."""
    stack = work.stack
    stack[0] = 3 * t0
    stack[1] = 3 * t0 + 1
    stack[2] = 3 * t0 + 2
    sp = 3
    for kk in range(3):
        a = adj[t0, kk]
        tn = a // 3
        for jj in range(3):
            stack[sp] = 3 * tn + jj
            sp += 1
    return lawson(pos, tri, off, adj, cc, Lx, Ly, stack, sp, work.touched, work.counts, max_flips)


@njit(inline="always", error_model="numpy")
def _compact(state, ring_buf, n, v, t1, t2):
    """Keep the layout packed after a removal: the last two triangles move into the freed slots ``t1``,
    ``t2``, and cell ``n - 1`` into index ``v``.

    :param state: the StateRecord.
    :param ring_buf: the ring buffer.
    :param n: the cells in use before the removal.
    :param v: the removed cell's index.
    :param t1: a freed triangle slot.
    :param t2: the other.
    :returns: OK, or NEED_REBUILD (the last cell's ring is broken)."""
    pos, tri, off, adj, cc = state.pos, state.tri, state.off, state.adj, state.cc
    ntri = 2 * n
    hi = max(t1, t2)
    lo = min(t1, t2)
    last = ntri - 1
    if hi != last:
        _move_triangle(tri, off, adj, cc, last, hi)
    last = ntri - 2
    if lo != last:
        _move_triangle(tri, off, adj, cc, last, lo)
    u = n - 1
    if u != v:
        deg = ring(u, cc, adj, tri, ring_buf)
        if deg < 0:
            return NEED_REBUILD
        for i in range(deg):
            c = ring_buf[i]
            tri[c // 3, c % 3] = v
        pos[v, 0] = pos[u, 0]
        pos[v, 1] = pos[u, 1]
        cc[v] = cc[u]
    return OK


@njit(error_model="numpy", nogil=True)
def remove(state, work, n, Lx, Ly, v, max_flips):
    """Remove cell ``v``: flip its degree down to 3 (:func:`_reduce_degree`), merge its three triangles
    (:func:`_merge_three`), restore Delaunay locally (:func:`_repair_hole`), then move cell ``n - 1`` into
    index ``v`` and the last two triangles into the freed slots (:func:`_compact`).

    :param state: the StateRecord of state.py.
    :param work: the ScratchRecord.
    :param n: the cells in use.
    :param Lx: the box's width.
    :param Ly: its height.
    :param v: the cell removed.
    :param max_flips: the flip budget.
    :returns: OK or NEED_REBUILD."""
    pos, tri, off, adj, cc = state.pos, state.tri, state.off, state.adj, state.cc
    ring_buf = work.ringbuf
    st = _reduce_degree(pos, tri, off, adj, cc, v, Lx, Ly, ring_buf, work.counts)
    if st != OK:
        return st
    t0, t1, t2 = _merge_three(tri, off, adj, cc, ring_buf)
    if t0 < 0:
        return NEED_REBUILD
    st = _repair_hole(pos, tri, off, adj, cc, Lx, Ly, work, t0, max_flips)
    if st != OK:
        return st
    return _compact(state, ring_buf, n, v, t1, t2)


def add_cell(t, near, offset, cell_type, angle):
    """Tissue.add_cell: checks, then :func:`insert` (a global rebuild if it cannot finish locally)."""
    t._geometry()
    off = np.asarray(offset, dtype=np.float64)
    if off.shape != (2,) or not np.all(np.isfinite(off)):
        raise ValueError(f"offset = {offset!r} must be two finite numbers")
    near = int(near)
    if not 0 <= near < t._n:
        raise ValueError(f"near = {near} is out of range; allowed: 0..{t._n - 1}")
    ct = int(t._ctype[near] if cell_type is None else cell_type)
    if not 0 <= ct < len(t._types):
        raise ValueError(f"cell_type = {cell_type} is out of range; allowed: 0..{len(t._types) - 1}")
    spacing = math.sqrt(t._Lx * t._Ly / t._n)
    d = t._pos[: t._n] - (t._pos[near] + off)
    d[:, 0] -= t._Lx * np.round(d[:, 0] / t._Lx)
    d[:, 1] -= t._Ly * np.round(d[:, 1] / t._Ly)
    j = int(np.argmin(np.hypot(d[:, 0], d[:, 1])))
    if math.hypot(*d[j]) < MIN_SEPARATION * spacing:
        raise ValueError(f"the new cell would be {math.hypot(*d[j]):.3g} from cell {j}; allowed: separation >= "
                         f"{MIN_SEPARATION:g} x mean spacing = {MIN_SEPARATION * spacing:.3g}")
    if t._n + 1 > t._cap:
        t._alloc(max(t._n + 1, int(t._cap * 1.5) + 8))
    n = t._n
    t._counts[:] = 0
    st = insert(t._records[0], t._records[2], n, t._Lx, t._Ly, near, off[0], off[1], 10 * n + 1000)
    t._stats["flips"] += int(t._counts[C_FLIPS])
    t._pol[n] = (math.cos(float(angle)), math.sin(float(angle)))
    t._ctype[n] = ct
    t._n = n + 1
    if st != OK:
        t._pos[n] = t._pos[near] + off
        t._rebuild("insert")
    t._moved()
    return n


def remove_cell(t, i):
    """Tissue.remove_cell: checks, then :func:`remove` (a global rebuild if it cannot finish locally)."""
    t._geometry()
    i = int(i)
    n = t._n
    if not 0 <= i < n:
        raise ValueError(f"cell index {i} is out of range; allowed: 0..{n - 1}")
    if n - 1 < MIN_CELLS:
        raise ValueError(f"removing a cell would leave {n - 1} < {MIN_CELLS} cells")
    t._counts[:] = 0
    st = remove(t._records[0], t._records[2], n, t._Lx, t._Ly, i, 10 * n + 1000)
    t._stats["flips"] += int(t._counts[C_FLIPS])
    t._pol[i] = t._pol[n - 1]
    t._ctype[i] = t._ctype[n - 1]
    if st != OK:
        t._pos[i] = t._pos[n - 1]
        t._n = n - 1
        t._rebuild("remove")
    else:
        t._n = n - 1
    t._moved()
