"""The global build of the periodic Delaunay triangulation (Python + scipy's Qhull): the points plus a margin
of their periodic images are triangulated, and the triangles folded onto the torus into the layout of
:mod:`.triangulation` (which re-exports :func:`build`).  Done once per tissue and then only as a counted
fallback (:func:`.triangulation.rebuild`).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay


class TriangulationError(ValueError):
    """The points admit no valid periodic triangulation of this kind."""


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


def _images(q, Lx, Ly, w):
    """The points and their periodic images within a margin ``w`` of the box.

    :param q: the (n, 2) points, in the box.
    :param Lx: the box's width.
    :param Ly: its height.
    :param w: the margin.
    :returns: ``(ext, orig, img)``: the points, the index of the cell each is an image of, and its image
        offset (ix, iy)."""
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
    return np.concatenate(pts), np.concatenate(orig), np.concatenate(img).astype(np.int32)


def _try_fold(ext, orig, img, n, Lx, Ly, w):
    """One attempt: Qhull's triangulation of the points and images, folded onto the torus, and its checks.

    :param ext: the points and images (:func:`_images`).
    :param orig: the cell of each.
    :param img: the image offset of each.
    :param n: the cells.
    :param Lx: the box's width.
    :param Ly: its height.
    :param w: the image margin.
    :returns: ``(tri, off, adj, problem)``: the triangulation and None, or Nones and what went wrong."""
    try:
        d = Delaunay(ext)
    except Exception as exc:  # Qhull refuses collinear/degenerate input
        return None, None, None, f"Qhull failed: {exc.__class__.__name__}"
    s = _fold(ext, orig, img, d.simplices.astype(np.int64), n)
    if len(s) != 2 * n:
        return None, None, None, f"{len(s)} triangles, expected {2 * n}"
    P = ext[s]
    cen, rad, _ = _circumcircles(P[:, 0], P[:, 1], P[:, 2])
    inside = ((cen[:, 0] - rad >= -w) & (cen[:, 0] + rad <= Lx + w)
              & (cen[:, 1] - rad >= -w) & (cen[:, 1] + rad <= Ly + w))
    if not inside.all():
        return None, None, None, "circumcircle leaves the image margin"
    tri = orig[s].astype(np.int32)
    off = img[s].astype(np.int32)
    if np.any(tri[:, 0] == tri[:, 1]) or np.any(tri[:, 1] == tri[:, 2]) or np.any(tri[:, 0] == tri[:, 2]):
        return None, None, None, "a triangle touches one cell twice (too few cells for the box)"
    adj = _adjacency(tri, off, n)
    if adj is None:
        return None, None, None, "edges do not pair up (cocircular ties broken inconsistently)"
    return tri, off, adj, None


def _next_attempt(problem, w, jitter, spacing, Lx, Ly, n):
    """How the next attempt differs after one that failed: a wider image margin (a large empty region or long
    edge reaches past it), else jittered copies of the points (exactly cocircular ties broken inconsistently
    between images: the true points are kept, and the first in-circle check flips whatever the jitter decided
    wrongly), jitter growing tenfold up to 1e-6 spacings.

    :param problem: what went wrong (:func:`_try_fold`).
    :param w: the margin tried.
    :param jitter: the jitter tried.
    :param spacing: the mean cell spacing.
    :param Lx: the box's width.
    :param Ly: its height.
    :param n: the cells.
    :returns: ``(w, jitter)`` for the next attempt.
    :raises TriangulationError: when neither can change any more."""
    can_widen = w < min(Lx, Ly)
    cocircular = "pair up" in problem or "Qhull" in problem
    if can_widen and not (cocircular and jitter == 0.0):
        return min(2 * w, min(Lx, Ly)), jitter
    if jitter == 0.0:
        return w, 1e-9 * spacing
    if jitter < 1e-6 * spacing:
        return w, jitter * 10.0
    raise TriangulationError(
        f"no valid periodic Delaunay triangulation for n={n} cells in box {Lx:g} x {Ly:g}: {problem}")


def _sorted_layout(tri, off, adj, n):
    """The triangles sorted by their first (lowest-index) corner for locality, the adjacency renumbered to
    match, and a corner of every cell.

    :param tri: the folded triangles' corners.
    :param off: their image offsets.
    :param adj: their adjacency (corner ids).
    :param n: the cells.
    :returns: ``(tri, off, adj, cc)``, contiguous."""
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
    return tri, off, np.ascontiguousarray(adj), cc


def build(pos, Lx, Ly, jitter_seed=0):
    """Periodic Delaunay triangulation of wrapped points ``pos`` (n, 2): Qhull on the points plus a margin of
    images (:func:`_images`, :func:`_try_fold`), retried with a wider margin or jittered points
    (:func:`_next_attempt`), at most 16 attempts.

    :param pos: the (n, 2) points, in the box.
    :param Lx: the box's width.
    :param Ly: its height.
    :param jitter_seed: the seed of the jitter's random numbers.
    :returns: ``(tri, off, adj, cc, info)`` (``info``: the margin, jitter and attempts used).
    :raises TriangulationError: when no valid periodic triangulation is found (too few or collinear points)."""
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
        ext, orig, img = _images(q, Lx, Ly, w)
        tri, off, adj, problem = _try_fold(ext, orig, img, n, Lx, Ly, w)
        if problem is None:
            break
        w, jitter = _next_attempt(problem, w, jitter, spacing, Lx, Ly, n)
        if attempts > 16:
            raise TriangulationError(f"periodic triangulation failed after {attempts} attempts: {problem}")
    tri, off, adj, cc = _sorted_layout(tri, off, adj, n)
    return tri, off, adj, cc, {"margin": w, "jitter": jitter, "attempts": attempts}
