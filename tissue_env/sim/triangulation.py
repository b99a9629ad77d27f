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
from scipy.spatial import Delaunay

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
from .predicates import incircle, orient

# status codes, counter slots and rebuild reasons: codes.py


class TriangulationError(ValueError):
    """The points admit no valid periodic triangulation of this kind."""


# ---------------------------------------------------------------------------
# global build (Python + scipy)
# ---------------------------------------------------------------------------

def _circumcircles(p0, p1, p2):
    b = p1 - p0
    c = p2 - p0
    d = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    b2 = (b * b).sum(1)
    c2 = (c * c).sum(1)
    hx = (c[:, 1] * b2 - b[:, 1] * c2) / d
    hy = (b[:, 0] * c2 - c[:, 0] * b2) / d
    return p0 + np.stack([hx, hy], 1), np.hypot(hx, hy), d


def _fold(ext, orig, img, simp, n):
    o = orig[simp]
    kmin = np.argmin(o, axis=1)
    rows = np.arange(len(simp))
    omin = o[rows, kmin]
    unique_min = (o == omin[:, None]).sum(1) == 1
    central = (img[simp[rows, kmin]] == 0).all(1)
    keep = unique_min & central
    s = simp[keep]
    k0 = kmin[keep]
    order = (k0[:, None] + np.arange(3)[None, :]) % 3
    s = np.take_along_axis(s, order, axis=1)
    p = ext[s]
    cr = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    neg = cr < 0
    s[neg] = s[neg][:, [0, 2, 1]]
    return s


def _adjacency(tri, off, n):
    """adj[t, j] as corner ids; None if some edge has no unique twin."""
    m = len(tri)
    j = np.arange(3)
    a = tri[:, (j + 1) % 3]
    b = tri[:, (j + 2) % 3]
    rel = off[:, (j + 2) % 3] - off[:, (j + 1) % 3]
    if np.abs(rel).max() > 3:
        return None
    base = np.int64(7)

    def key(u, v, r):
        return ((u.astype(np.int64) * n + v) * base + (r[..., 0] + 3)) * base + (r[..., 1] + 3)

    k = key(a, b, rel).ravel()
    tw = key(b, a, -rel).ravel()
    order = np.argsort(k, kind="stable")
    ks = k[order]
    if np.any(ks[1:] == ks[:-1]):
        return None
    pos = np.searchsorted(ks, tw)
    if np.any(pos >= len(ks)):
        return None
    if np.any(ks[pos] != tw):
        return None
    corner = order[pos]  # flat index 3*t' + j' of the twin directed edge
    return corner.reshape(m, 3).astype(np.int32)


def build(pos, Lx, Ly, jitter_seed=0):
    """Periodic Delaunay triangulation of wrapped points ``pos`` (n, 2).

    Returns ``(tri, off, adj, cc, info)``.  Raises TriangulationError when no
    valid periodic triangulation is found (too few or collinear points).
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    spacing = np.sqrt(Lx * Ly / n)
    w = min(3.0 * spacing, min(Lx, Ly))
    jitter = 0.0
    rng = np.random.default_rng(jitter_seed)
    attempts = 0
    while True:
        attempts += 1
        q = pos if jitter == 0.0 else pos + rng.uniform(-jitter, jitter, pos.shape)
        pts, orig, img = [], [], []
        for ix in (-1, 0, 1):
            for iy in (-1, 0, 1):
                x = q[:, 0] + ix * Lx
                y = q[:, 1] + iy * Ly
                sel = (x >= -w) & (x <= Lx + w) & (y >= -w) & (y <= Ly + w)
                idx = np.nonzero(sel)[0]
                pts.append(np.stack([x[idx], y[idx]], 1))
                orig.append(idx)
                img.append(np.tile([ix, iy], (len(idx), 1)))
        ext = np.concatenate(pts)
        orig = np.concatenate(orig)
        img = np.concatenate(img).astype(np.int32)
        problem = None
        try:
            d = Delaunay(ext)
        except Exception as exc:  # Qhull refuses collinear/degenerate input
            problem = f"Qhull failed: {exc.__class__.__name__}"
        if problem is None:
            s = _fold(ext, orig, img, d.simplices.astype(np.int64), n)
            if len(s) != 2 * n:
                problem = f"{len(s)} triangles, expected {2 * n}"
            else:
                P = ext[s]
                cen, rad, _ = _circumcircles(P[:, 0], P[:, 1], P[:, 2])
                inside = ((cen[:, 0] - rad >= -w) & (cen[:, 0] + rad <= Lx + w)
                          & (cen[:, 1] - rad >= -w) & (cen[:, 1] + rad <= Ly + w))
                if not inside.all():
                    problem = "circumcircle leaves the image margin"
                else:
                    tri = orig[s].astype(np.int32)
                    off = img[s].astype(np.int32)
                    if np.any(tri[:, 0] == tri[:, 1]) or np.any(tri[:, 1] == tri[:, 2]) or np.any(tri[:, 0] == tri[:, 2]):
                        problem = "a triangle touches one cell twice (too few cells for the box)"
                    else:
                        adj = _adjacency(tri, off, n)
                        if adj is None:
                            problem = "edges do not pair up (cocircular ties broken inconsistently)"
        if problem is None:
            break
        can_widen = w < min(Lx, Ly)
        cocircular = "pair up" in problem or "Qhull" in problem
        if can_widen and not (cocircular and jitter == 0.0):
            # a large empty region (or long edge) reaches past the image margin
            w = min(2 * w, min(Lx, Ly))
        elif jitter == 0.0:
            # exactly cocircular ties broken inconsistently between images:
            # triangulate slightly jittered copies (the true points are kept;
            # the first in-circle check flips whatever the jitter decided wrongly)
            jitter = 1e-9 * spacing
        elif jitter < 1e-6 * spacing:
            jitter *= 10.0
        else:
            raise TriangulationError(
                f"no valid periodic Delaunay triangulation for n={n} cells in box {Lx:g} x {Ly:g}: {problem}")
        if attempts > 16:
            raise TriangulationError(f"periodic triangulation failed after {attempts} attempts: {problem}")
    # triangles sorted by their first (lowest-index) corner for locality
    order = np.lexsort((tri[:, 1], tri[:, 0]))
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    tri = np.ascontiguousarray(tri[order])
    off = np.ascontiguousarray(off[order])
    adj = adj[order]
    adj = (inv[adj // 3] * 3 + adj % 3).astype(np.int32)
    cc = np.empty(n, dtype=np.int32)
    flat = np.arange(3 * len(tri), dtype=np.int32)
    cc[tri.ravel()[::-1]] = flat[::-1]
    return tri, off, np.ascontiguousarray(adj), cc, {"margin": w, "jitter": jitter, "attempts": attempts}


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


@njit(error_model="numpy", nogil=True)
def flip(pos, tri, off, adj, cc, t, j, Lx, Ly):
    """Flip the edge opposite corner j of triangle t.  Returns False (and
    changes nothing) when the quad is not strictly convex or the two triangles
    are tangled with each other (tiny periodic boxes)."""
    a_tn = adj[t, j]
    n = a_tn // 3
    m = a_tn % 3
    if n == t:
        return False
    j1 = (j + 1) % 3
    j2 = (j + 2) % 3
    m1 = (m + 1) % 3
    m2 = (m + 2) % 3
    p = tri[t, j]
    q = tri[t, j1]
    r = tri[t, j2]
    s = tri[n, m]
    A = adj[t, j1]
    B = adj[t, j2]
    C = adj[n, m1]
    D = adj[n, m2]
    At = A // 3
    Bt = B // 3
    Ct = C // 3
    Dt = D // 3
    if At == t or At == n or Bt == t or Bt == n or Ct == t or Ct == n or Dt == t or Dt == n:
        return False
    opx = off[t, j, 0]
    opy = off[t, j, 1]
    oqx = off[t, j1, 0]
    oqy = off[t, j1, 1]
    orx = off[t, j2, 0]
    ory = off[t, j2, 1]
    osx = off[n, m, 0] + oqx - off[n, m2, 0]
    osy = off[n, m, 1] + oqy - off[n, m2, 1]
    px = pos[p, 0] + opx * Lx
    py = pos[p, 1] + opy * Ly
    qx = pos[q, 0] + oqx * Lx
    qy = pos[q, 1] + oqy * Ly
    rx = pos[r, 0] + orx * Lx
    ry = pos[r, 1] + ory * Ly
    sx = pos[s, 0] + osx * Lx
    sy = pos[s, 1] + osy * Ly
    if orient(px, py, qx, qy, sx, sy) <= 0.0 or orient(sx, sy, rx, ry, px, py) <= 0.0:
        return False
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
    adj[t, 0] = C
    adj[t, 1] = 3 * n + 1
    adj[t, 2] = B
    adj[n, 0] = A
    adj[n, 1] = 3 * t + 1
    adj[n, 2] = D
    adj[At, A % 3] = 3 * n
    adj[Bt, B % 3] = 3 * t + 2
    adj[Ct, C % 3] = 3 * t
    adj[Dt, D % 3] = 3 * n + 2
    cc[p] = 3 * t
    cc[q] = 3 * t + 1
    cc[s] = 3 * t + 2
    cc[r] = 3 * n + 1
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
