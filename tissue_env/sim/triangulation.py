"""Periodic Delaunay triangulation of a rectangular torus, kept between steps.

Layout (all contiguous, sized for a capacity, ``2 n`` triangles in use):

``tri[t, k]``   cell index of corner ``k`` of triangle ``t`` (counter-clockwise)
``off[t, k]``   integer image offset (ix, iy) of that corner: the corner sits at
                ``pos[tri[t, k]] + (ix * Lx, iy * Ly)``.  Positions are kept
                unwrapped between rebuilds, so offsets stay valid as cells move.
``adj[t, j]``   the neighbour across the edge opposite corner ``j``, encoded as a
                corner id ``3 * t' + j'`` where ``j'`` is the corner of ``t'``
                opposite the shared edge.
``cc[v]``       one corner id ``3 * t + k`` with ``tri[t, k] == v``: the start
                of the walk around cell ``v``.

Around cell ``v`` at corner ``(t, k)`` the next triangle counter-clockwise is
``adj[t, (k + 1) % 3]`` (``v`` sits at its corner ``(j' + 1) % 3``), the previous
one is ``adj[t, (k + 2) % 3]`` (``v`` at ``(j' + 2) % 3``).

A global rebuild (scipy's Qhull on the points plus a margin of images, folded
onto the torus) is done once and then only as a counted fallback.  Every step
the triangulation is checked edge by edge and repaired by Lawson flips with
the filtered in-circle predicate of :mod:`predicates`; single insertions and
removals are local (:mod:`.edits`).
"""
from __future__ import annotations

import numpy as np

from ._jit import njit
from .codes import (  # noqa: F401
    C_FLIP_CELL,
    C_FLIP_CELL2,
    C_FLIPS,
    C_REASON,
    C_STEP_FLIPS,
    C_TOUCHED,
    NEED_REBUILD,
    OK,
    R_FLIP_BUDGET,
    R_FLIP_STACK,
    R_NONCONVEX,
    REASONS,
)
from .global_build import TriangulationError, _adjacency, _circumcircles, _fold, build  # noqa: F401
from .predicates import incircle, orient

# status codes, counter slots and rebuild reasons: codes.py


# ---------------------------------------------------------------------------
# global build (Python + scipy: global_build.py)
# ---------------------------------------------------------------------------

def rebuild(t, reason):
    """A global rebuild of tissue ``t``'s triangulation (wrap the positions into the box, :func:`build`),
    counted in its stats with the step and ``reason``; then the Delaunay check at the true points."""
    n = t._n
    wrap(t._pos, t._tri, t._off, n, 2 * n, t._Lx, t._Ly, t._shift)
    try:
        tri, off, adj, cc, _ = build(t._pos[:n].copy(), t._Lx, t._Ly)
    except TriangulationError as exc:
        raise ValueError(str(exc)) from None
    t._tri[: 2 * n] = tri
    t._off[: 2 * n] = off
    t._adj[: 2 * n] = adj
    t._cc[:n] = cc
    t._stats["rebuilds"] += 1
    t._stats["rebuild_reasons"].append((t._step, reason))
    # a jittered build may leave a few edges to flip for the true points
    t._check_topology()
    t._moved()


def edge_set(tri, off, ntri):
    """Canonical set of undirected periodic edges ``(i, j, dx, dy)`` with ``i < j``."""
    tri = tri[:ntri]
    off = off[:ntri]
    out = set()
    for j in range(3):
        a = tri[:, (j + 1) % 3]
        b = tri[:, (j + 2) % 3]
        rel = off[:, (j + 2) % 3] - off[:, (j + 1) % 3]
        swap = a > b
        i1 = np.where(swap, b, a)
        i2 = np.where(swap, a, b)
        r = np.where(swap[:, None], -rel, rel)
        for e in zip(i1.tolist(), i2.tolist(), r[:, 0].tolist(), r[:, 1].tolist()):
            out.add(e)
    return out


# ---------------------------------------------------------------------------
# compiled topology operations
# ---------------------------------------------------------------------------

@njit(inline="always", error_model="numpy")
def corner_xy(pos, off, tri, t, k, Lx, Ly):
    v = tri[t, k]
    return pos[v, 0] + off[t, k, 0] * Lx, pos[v, 1] + off[t, k, 1] * Ly


@njit(error_model="numpy", nogil=True)
def edge_incircle(pos, tri, off, adj, t, j, Lx, Ly):
    """In-circle value of the neighbour's far vertex against triangle t (see predicates)."""
    a = adj[t, j]
    n = a // 3
    m = a % 3
    j1 = (j + 1) % 3
    j2 = (j + 2) % 3
    m2 = (m + 2) % 3  # tri[n, m2] == tri[t, j1]
    px, py = corner_xy(pos, off, tri, t, j, Lx, Ly)
    qx, qy = corner_xy(pos, off, tri, t, j1, Lx, Ly)
    rx, ry = corner_xy(pos, off, tri, t, j2, Lx, Ly)
    s = tri[n, m]
    sx = pos[s, 0] + (off[n, m, 0] + off[t, j1, 0] - off[n, m2, 0]) * Lx
    sy = pos[s, 1] + (off[n, m, 1] + off[t, j1, 1] - off[n, m2, 1]) * Ly
    return incircle(px, py, qx, qy, rx, ry, sx, sy)


@njit(inline="always", error_model="numpy")
def _tangled(adj, t, j, n, m):
    """Whether the two triangles of a flip are tangled with each other (tiny periodic boxes): an outer edge
    of the quad leads back into one of them.

    :param adj: the neighbour corners.
    :param t: the first triangle.
    :param j: the corner of ``t`` opposite the edge.
    :param n: the second triangle.
    :param m: the corner of ``n`` opposite the edge."""
    At = adj[t, (j + 1) % 3] // 3
    Bt = adj[t, (j + 2) % 3] // 3
    Ct = adj[n, (m + 1) % 3] // 3
    Dt = adj[n, (m + 2) % 3] // 3
    return At == t or At == n or Bt == t or Bt == n or Ct == t or Ct == n or Dt == t or Dt == n


@njit(inline="always", error_model="numpy")
def _far_offset(off, t, j, n, m):
    """The image offset of the far corner ``s`` of triangle ``n`` in the frame of triangle ``t``.

    :param off: the corners' image offsets.
    :param t: the first triangle.
    :param j: the corner of ``t`` opposite the edge.
    :param n: the second triangle.
    :param m: the corner of ``n`` opposite the edge (``s``).
    :returns: ``(osx, osy)``."""
    j1 = (j + 1) % 3
    m2 = (m + 2) % 3  # tri[n, m2] == tri[t, j1]
    return off[n, m, 0] + off[t, j1, 0] - off[n, m2, 0], off[n, m, 1] + off[t, j1, 1] - off[n, m2, 1]


@njit(inline="always", error_model="numpy")
def _strictly_convex(pos, tri, off, t, j, n, m, Lx, Ly):
    """Whether the quad (p, q, s, r) of the edge q-r between triangles ``t`` = (p, q, r) and ``n`` (far
    corner ``s``) is strictly convex at the new edge's ends, so that the flip to p-s is valid.

    :param pos: the cells' positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param t: the first triangle.
    :param j: the corner of ``t`` opposite the edge (``p``).
    :param n: the second triangle.
    :param m: the corner of ``n`` opposite the edge (``s``).
    :param Lx: the box's width.
    :param Ly: its height."""
    j1 = (j + 1) % 3
    j2 = (j + 2) % 3
    p = tri[t, j]
    q = tri[t, j1]
    r = tri[t, j2]
    s = tri[n, m]
    osx, osy = _far_offset(off, t, j, n, m)
    px = pos[p, 0] + off[t, j, 0] * Lx
    py = pos[p, 1] + off[t, j, 1] * Ly
    qx = pos[q, 0] + off[t, j1, 0] * Lx
    qy = pos[q, 1] + off[t, j1, 1] * Ly
    rx = pos[r, 0] + off[t, j2, 0] * Lx
    ry = pos[r, 1] + off[t, j2, 1] * Ly
    sx = pos[s, 0] + osx * Lx
    sy = pos[s, 1] + osy * Ly
    return not (orient(px, py, qx, qy, sx, sy) <= 0.0 or orient(sx, sy, rx, ry, px, py) <= 0.0)


@njit(inline="always", error_model="numpy")
def _flip_corners(tri, off, t, j, n, m):
    """Write the flipped triangles' corners: (p, q, s) in slot ``t`` and (s, r, p) in slot ``n``, with their
    image offsets in ``t``'s frame.

    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param t: the first triangle, (p, q, r).
    :param j: the corner of ``t`` opposite the edge (``p``).
    :param n: the second triangle.
    :param m: the corner of ``n`` opposite the edge (``s``).
    :returns: ``(p, q, r, s)``."""
    j1 = (j + 1) % 3
    j2 = (j + 2) % 3
    p = tri[t, j]
    q = tri[t, j1]
    r = tri[t, j2]
    s = tri[n, m]
    opx = off[t, j, 0]
    opy = off[t, j, 1]
    oqx = off[t, j1, 0]
    oqy = off[t, j1, 1]
    orx = off[t, j2, 0]
    ory = off[t, j2, 1]
    osx, osy = _far_offset(off, t, j, n, m)
    tri[t, 0] = p
    tri[t, 1] = q
    tri[t, 2] = s
    off[t, 0, 0] = opx
    off[t, 0, 1] = opy
    off[t, 1, 0] = oqx
    off[t, 1, 1] = oqy
    off[t, 2, 0] = osx
    off[t, 2, 1] = osy
    tri[n, 0] = s
    tri[n, 1] = r
    tri[n, 2] = p
    off[n, 0, 0] = osx
    off[n, 0, 1] = osy
    off[n, 1, 0] = orx
    off[n, 1, 1] = ory
    off[n, 2, 0] = opx
    off[n, 2, 1] = opy
    return p, q, r, s


@njit(inline="always", error_model="numpy")
def _flip_links(adj, cc, t, j, n, m, p, q, r, s):
    """Write the flipped triangles' adjacency (with each other and with the quad's four outer neighbours)
    and a corner of each of the quad's cells.

    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param t: the first triangle.
    :param j: its corner opposite the old edge.
    :param n: the second triangle.
    :param m: its corner opposite the old edge.
    :param p: the first triangle's corner ``j``.
    :param q: its next corner.
    :param r: the one after.
    :param s: the second triangle's corner ``m``."""
    A = adj[t, (j + 1) % 3]
    B = adj[t, (j + 2) % 3]
    C = adj[n, (m + 1) % 3]
    D = adj[n, (m + 2) % 3]
    adj[t, 0] = C
    adj[t, 1] = 3 * n + 1
    adj[t, 2] = B
    adj[n, 0] = A
    adj[n, 1] = 3 * t + 1
    adj[n, 2] = D
    adj[A // 3, A % 3] = 3 * n
    adj[B // 3, B % 3] = 3 * t + 2
    adj[C // 3, C % 3] = 3 * t
    adj[D // 3, D % 3] = 3 * n + 2
    cc[p] = 3 * t
    cc[q] = 3 * t + 1
    cc[s] = 3 * t + 2
    cc[r] = 3 * n + 1


@njit(error_model="numpy", nogil=True)
def flip(pos, tri, off, adj, cc, t, j, Lx, Ly):
    """Flip the edge opposite corner ``j`` of triangle ``t`` (:func:`_flip_corners`, :func:`_flip_links`).

    :param pos: the cells' positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param t: the triangle.
    :param j: its corner opposite the edge.
    :param Lx: the box's width.
    :param Ly: its height.
    :returns: True, or False (and nothing changed) when the quad is not strictly convex or the two triangles
        are tangled with each other (tiny periodic boxes)."""
    a_tn = adj[t, j]
    n = a_tn // 3
    m = a_tn % 3
    if n == t:
        return False
    if _tangled(adj, t, j, n, m):
        return False
    if not _strictly_convex(pos, tri, off, t, j, n, m, Lx, Ly):
        return False
    p, q, r, s = _flip_corners(tri, off, t, j, n, m)
    _flip_links(adj, cc, t, j, n, m, p, q, r, s)
    return True


@njit(error_model="numpy", nogil=True)
def lawson(pos, tri, off, adj, cc, Lx, Ly, stack, sp, touched, counts, max_flips):
    """Flip every non-Delaunay edge reachable from the edges on the stack.

    ``stack`` holds corner ids (edge opposite that corner); ``sp`` entries are
    in use.  Flipped triangles are appended to ``touched`` (count in
    ``counts[C_TOUCHED]``); flips are counted in ``counts[C_FLIPS]`` and in the
    step's ``counts[C_STEP_FLIPS]``.  Returns OK, or NEED_REBUILD: the step's
    flips passed ``max_flips`` (R_FLIP_BUDGET, the cells of the edge last
    flipped in counts[C_FLIP_CELL], [C_FLIP_CELL2]: an error, see driver.py),
    the stack overflows (R_FLIP_STACK), or a flip is impossible (R_NONCONVEX:
    non-convex quad, the triangulation is tangled).
    """
    cap = stack.shape[0]
    tcap = touched.shape[0]
    while sp > 0:
        sp -= 1
        c = stack[sp]
        t = c // 3
        j = c % 3
        if edge_incircle(pos, tri, off, adj, t, j, Lx, Ly) > 0.0:
            n = adj[t, j] // 3
            if not flip(pos, tri, off, adj, cc, t, j, Lx, Ly):
                counts[C_REASON] = R_NONCONVEX
                return NEED_REBUILD
            counts[C_FLIPS] += 1
            counts[C_STEP_FLIPS] += 1
            if counts[C_STEP_FLIPS] > max_flips:
                counts[C_REASON] = R_FLIP_BUDGET
                counts[C_FLIP_CELL] = tri[t, 0]  # the new edge: corners 0 and 2 of t (flip's layout)
                counts[C_FLIP_CELL2] = tri[t, 2]
                return NEED_REBUILD
            if sp + 4 > cap:
                counts[C_REASON] = R_FLIP_STACK
                return NEED_REBUILD
            stack[sp] = 3 * t
            stack[sp + 1] = 3 * t + 2
            stack[sp + 2] = 3 * n
            stack[sp + 3] = 3 * n + 2
            sp += 4
            k = counts[C_TOUCHED]
            if k + 2 <= tcap:
                touched[k] = t
                touched[k + 1] = n
                counts[C_TOUCHED] = k + 2
            else:
                counts[C_TOUCHED] = tcap + 1  # overflow marker: caller recomputes everything
    return OK


@njit(error_model="numpy", nogil=True)
def wrap(pos, tri, off, n, ntri, Lx, Ly, shift):
    """Bring every position into [0, L) and shift the corner offsets to match."""
    moved = False
    for v in range(n):
        sx = np.floor(pos[v, 0] / Lx)
        sy = np.floor(pos[v, 1] / Ly)
        shift[v, 0] = int(sx)
        shift[v, 1] = int(sy)
        if sx != 0.0 or sy != 0.0:
            moved = True
            pos[v, 0] -= sx * Lx
            pos[v, 1] -= sy * Ly
            # rounding can land exactly on L
            if pos[v, 0] >= Lx:
                pos[v, 0] -= Lx
                shift[v, 0] += 1
            if pos[v, 1] >= Ly:
                pos[v, 1] -= Ly
                shift[v, 1] += 1
    if moved:
        for t in range(ntri):
            for k in range(3):
                v = tri[t, k]
                off[t, k, 0] += shift[v, 0]
                off[t, k, 1] += shift[v, 1]
    # keep offsets small: make corner 0 of every triangle sit in the central image
    for t in range(ntri):
        ox = off[t, 0, 0]
        oy = off[t, 0, 1]
        if ox != 0 or oy != 0:
            for k in range(3):
                off[t, k, 0] -= ox
                off[t, k, 1] -= oy
