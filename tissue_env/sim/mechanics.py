"""Voronoi geometry, energy and analytic forces on the kept triangulation.

Each Voronoi vertex is the circumcentre ``h_t`` of a Delaunay triangle.  The
passes, all over contiguous arrays:

``circumcentres``  per triangle: ``dvec[t, k] = h_t - r_corner_k`` (the vertex
                   seen from each of its three cells; frame independent).
``edge_pass``      per Delaunay edge, once: the dual Voronoi edge
                   ``e = h_n - h_t``, its length, and its shoelace share of the
                   two cells' areas and perimeters.
``force_pass``     per triangle: ``g_t = dE/dh_t = sum over its 3 cells of
                   K (a - a0) da/dh + gamma (p - p0) dp/dh``, written with the
                   dual edges alone, then ``F_i -= (dh_t/dr_i)^T g_t`` for its
                   corners with the analytic Jacobian of the circumcentre.

Voronoi edges shorter than ``EDGE_EPS`` (exactly cocircular quads, e.g. a
square lattice) contribute no perimeter gradient: the perimeter is not
differentiable there and the symmetric choice is zero.
"""
import numpy as np

from ._jit import njit
from .params import COL

EDGE_EPS = 1e-12
# relative weight of the area terms in local_stiffness (calibrated with the
# perimeter terms by python -m studies.numerics.calibrate_guard: the bare sums overshoot the
# area part of lambda_max ~4x more than the perimeter part)
K_WEIGHT = 0.25
_K = COL["K"]
_A0 = COL["a0"]
_G = COL["gamma"]
_P0 = COL["p0"]


@njit(inline="always", error_model="numpy")
def _circ(pos, tri, off, t, Lx, Ly, dvec):
    v0 = tri[t, 0]
    v1 = tri[t, 1]
    v2 = tri[t, 2]
    ax = pos[v0, 0] + off[t, 0, 0] * Lx
    ay = pos[v0, 1] + off[t, 0, 1] * Ly
    bx = pos[v1, 0] + off[t, 1, 0] * Lx - ax
    by = pos[v1, 1] + off[t, 1, 1] * Ly - ay
    cx = pos[v2, 0] + off[t, 2, 0] * Lx - ax
    cy = pos[v2, 1] + off[t, 2, 1] * Ly - ay
    d = 2.0 * (bx * cy - by * cx)
    b2 = bx * bx + by * by
    c2 = cx * cx + cy * cy
    inv = 1.0 / d
    hx = (cy * b2 - by * c2) * inv
    hy = (bx * c2 - cx * b2) * inv
    dvec[t, 0, 0] = hx
    dvec[t, 0, 1] = hy
    dvec[t, 1, 0] = hx - bx
    dvec[t, 1, 1] = hy - by
    dvec[t, 2, 0] = hx - cx
    dvec[t, 2, 1] = hy - cy
    return d


@njit(inline="always", error_model="numpy")
def may_fail(t, j, adj, dvec, lim):
    """Circumcircle pre-test of edge j of t, done once per edge (from the
    triangle with the larger index): True when the neighbour's far vertex is
    inside t's circumcircle or within the pre-test's slack (``lim`` is
    R_t^2 (1 + tol))."""
    a = adj[t, j]
    nn = a // 3
    if nn >= t:
        return False
    m = a % 3
    m2 = (m + 2) % 3
    j1 = (j + 1) % 3
    x = dvec[nn, m2, 0] - dvec[nn, m, 0] - dvec[t, j1, 0]
    y = dvec[nn, m2, 1] - dvec[nn, m, 1] - dvec[t, j1, 1]
    return x * x + y * y < lim


@njit(error_model="numpy", nogil=True)
def circumcentres(pos, tri, off, ntri, Lx, Ly, dvec):
    """Fill dvec; return the index of the first non-positively oriented triangle or -1."""
    bad = -1
    for t in range(ntri):
        d = _circ(pos, tri, off, t, Lx, Ly, dvec)
        if not d > 0.0 and bad < 0:
            bad = t
    return bad


@njit(inline="always", error_model="numpy")
def dual_edge(t, j, a, tri, dvec, evec, il):
    """The Voronoi edge dual to Delaunay edge j of triangle t (neighbour
    corner id ``a``): stores ``e = h_n - h_t`` and ``1/|e|`` on both sides and
    returns ``(q, r, |e|, share of q's area, share of r's area)``."""
    nn = a // 3
    m = a % 3
    j1 = (j + 1) % 3
    j2 = (j + 2) % 3
    m2 = (m + 2) % 3
    qx = dvec[t, j1, 0]
    qy = dvec[t, j1, 1]
    x = dvec[nn, m2, 0] - qx
    y = dvec[nn, m2, 1] - qy
    ln = np.sqrt(x * x + y * y)
    inv = 1.0 / ln if ln > EDGE_EPS else 0.0
    evec[t, j, 0] = x
    evec[t, j, 1] = y
    evec[nn, m, 0] = -x
    evec[nn, m, 1] = -y
    il[t, j] = inv
    il[nn, m] = inv
    rx = dvec[t, j2, 0]
    ry = dvec[t, j2, 1]
    return tri[t, j1], tri[t, j2], ln, 0.5 * (x * qy - y * qx), 0.5 * (rx * y - ry * x)


@njit(error_model="numpy", nogil=True)
def edge_pass(tri, adj, ntri, n, dvec, evec, il, area, perim):
    """Per Delaunay edge, once: the dual Voronoi edge ``e = h_n - h_t``
    (stored on both sides), its inverse length, and its share of the two
    cells' areas (shoelace on the d vectors) and perimeters."""
    for v in range(n):
        area[v] = 0.0
        perim[v] = 0.0
    for t in range(ntri):
        for j in range(3):
            a = adj[t, j]
            if a // 3 < t:
                q, r, ln, aq, ar = dual_edge(t, j, a, tri, dvec, evec, il)
                perim[q] += ln
                perim[r] += ln
                area[q] += aq
                area[r] += ar


@njit(inline="always", error_model="numpy")
def cell_coefficients(v, ctype, table, area, perim, ka, gp):
    """Cell v's ka = dE/da = K (a - a0), gp = dE/dp = gamma (p - p0) (serial and threaded passes share it)."""
    ty = ctype[v]
    ka[v] = table[ty, _K] * (area[v] - table[ty, _A0])
    gp[v] = table[ty, _G] * (perim[v] - table[ty, _P0])


@njit(error_model="numpy", nogil=True)
def coefficients(n, ctype, table, area, perim, ka, gp):
    """ka = dE/da = K (a - a0), gp = dE/dp = gamma (p - p0) per cell."""
    for v in range(n):
        cell_coefficients(v, ctype, table, area, perim, ka, gp)


@njit(error_model="numpy", nogil=True)
def energy(n, ctype, table, area, perim):
    e = 0.0
    for v in range(n):
        ty = ctype[v]
        da = area[v] - table[ty, _A0]
        dp = perim[v] - table[ty, _P0]
        e += 0.5 * table[ty, _K] * da * da + 0.5 * table[ty, _G] * dp * dp
    return e


@njit(inline="always", error_model="numpy")
def circ_jacobian(t, dvec):
    """Jacobians of triangle t's circumcentre h with respect to its corners b and c (corner a's is
    I - J_b - J_c: translation invariance), from the corner-to-h vectors ``dvec[t]``: ``(bxx, byx, bxy,
    byy, cxx, cyx, cxy, cyy)``, ``bxy`` = d h_y / d b_x.  The force (:func:`triangle_force`) and the
    step-size guard (:func:`local_stiffness`) both use this one."""
    hx = dvec[t, 0, 0]
    hy = dvec[t, 0, 1]
    bx = hx - dvec[t, 1, 0]
    by = hy - dvec[t, 1, 1]
    cx = hx - dvec[t, 2, 0]
    cy = hy - dvec[t, 2, 1]
    inv = 1.0 / (2.0 * (bx * cy - by * cx))
    b2 = bx * bx + by * by
    c2 = cx * cx + cy * cy
    bxx = 2.0 * cy * (bx - hx) * inv
    byx = (c2 - 2.0 * cx * bx - 2.0 * cy * hy) * inv
    bxy = (2.0 * cy * by - c2 + 2.0 * cx * hx) * inv
    byy = 2.0 * cx * (hy - by) * inv
    cxx = 2.0 * by * (hx - cx) * inv
    cyx = (2.0 * bx * cx - b2 + 2.0 * by * hy) * inv
    cxy = (b2 - 2.0 * by * cy - 2.0 * bx * hx) * inv
    cyy = 2.0 * bx * (cy - hy) * inv
    return bxx, byx, bxy, byy, cxx, cyx, cxy, cyy


@njit(inline="always", error_model="numpy")
def triangle_force(t, tri, dvec, evec, il, ka, gp, use_perim):
    """dE/dh_t from the three dual edges, then (dh_t/dr_k)^T dE/dh_t for the
    three corners.  Returns the six components of -(J_k^T g)."""
    gx = 0.0
    gy = 0.0
    for j in range(3):
        q = tri[t, (j + 1) % 3]
        r = tri[t, (j + 2) % 3]
        ex = evec[t, j, 0]
        ey = evec[t, j, 1]
        c = 0.5 * (ka[r] - ka[q])
        gx += c * ey
        gy -= c * ex
        if use_perim:
            w = (gp[q] + gp[r]) * il[t, j]
            gx -= w * ex
            gy -= w * ey
    bxx, byx, bxy, byy, cxx, cyx, cxy, cyy = circ_jacobian(t, dvec)
    fbx = -(bxx * gx + byx * gy)
    fby = -(bxy * gx + byy * gy)
    fcx = -(cxx * gx + cyx * gy)
    fcy = -(cxy * gx + cyy * gy)
    # translation invariance: J_a + J_b + J_c = I
    fax = -gx - fbx - fcx
    fay = -gy - fby - fcy
    return fax, fay, fbx, fby, fcx, fcy


@njit(error_model="numpy", nogil=True)
def force_pass(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force):
    for v in range(n):
        force[v, 0] = 0.0
        force[v, 1] = 0.0
    for t in range(ntri):
        fax, fay, fbx, fby, fcx, fcy = triangle_force(t, tri, dvec, evec, il, ka, gp, use_perim)
        a = tri[t, 0]
        b = tri[t, 1]
        c = tri[t, 2]
        force[a, 0] += fax
        force[a, 1] += fay
        force[b, 0] += fbx
        force[b, 1] += fby
        force[c, 0] += fcx
        force[c, 1] += fcy


@njit(error_model="numpy", nogil=True)
def compute_all(state, geom, n, table, Lx, Ly, use_perim):
    """Geometry and forces for the current (valid) triangulation.  Returns the
    first badly oriented triangle (-1 if none).  ``state``, ``geom``: the records of state.py."""
    pos, tri, off, adj, ctype = state.pos, state.tri, state.off, state.adj, state.ctype
    dvec, evec, il, area, perim, ka, gp, force = geom.dvec, geom.evec, geom.il, geom.area, geom.perim, geom.ka, \
        geom.gp, geom.force
    ntri = 2 * n
    bad = circumcentres(pos, tri, off, ntri, Lx, Ly, dvec)
    edge_pass(tri, adj, ntri, n, dvec, evec, il, area, perim)
    coefficients(n, ctype, table, area, perim, ka, gp)
    force_pass(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force)
    return bad


@njit(error_model="numpy", nogil=True)
def retable(state, geom, n, table, use_perim):
    """What a change of the parameter table alone (positions unchanged) makes stale: the energy's
    coefficients and the forces, from the current areas, perimeters and dual edges (the last passes of
    :func:`compute_all`)."""
    coefficients(n, state.ctype, table, geom.area, geom.perim, geom.ka, geom.gp)
    force_pass(state.tri, 2 * n, n, geom.dvec, geom.evec, geom.il, geom.ka, geom.gp, use_perim, geom.force)


@njit(error_model="numpy", nogil=True)
def local_stiffness(tri, ntri, n, ctype, table, dvec, evec, il, ka, gp, lam_cell):
    """Per-cell estimate of the Hessian's largest eigenvalue near that cell.

    For each Voronoi vertex h_t: ``lambda_t = ||dh_t/dr||_F^2 * s_t`` with
    ``s_t`` the curvature of the energy in h_t (Gauss-Newton terms
    ``K |da/dh|^2 + gamma |dp/dh|^2`` plus the tension and pressure terms
    ``|gamma (p - p0)| / R_t + |K (a - a0)| / 2``, R_t the circumradius: a
    short Voronoi edge is not stiff, its two ends move together), summed over
    its three cells; a cell collects the lambda_t of its triangles.  The sum bounds the
    Gauss-Newton part of lambda_max up to the ring size (Cauchy-Schwarz);
    the guard scales it by a constant calibrated against power iteration.
    Fills ``lam_cell`` (:func:`bulk_stiffness` takes the guard's figure from it).
    """
    for v in range(n):
        lam_cell[v] = 0.0
    for t in range(ntri):
        bxx, byx, bxy, byy, cxx, cyx, cxy, cyy = circ_jacobian(t, dvec)
        hx = dvec[t, 0, 0]
        hy = dvec[t, 0, 1]
        axx = 1.0 - bxx - cxx
        ayx = -byx - cyx
        axy = -bxy - cxy
        ayy = 1.0 - byy - cyy
        w = (axx * axx + ayx * ayx + axy * axy + ayy * ayy + bxx * bxx + byx * byx + bxy * bxy + byy * byy
             + cxx * cxx + cyx * cyx + cxy * cxy + cyy * cyy)
        s = 0.0
        rinv = 1.0 / np.sqrt(hx * hx + hy * hy)
        for k in range(3):
            v = tri[t, k]
            ty = ctype[v]
            k1 = (k + 1) % 3
            k2 = (k + 2) % 3
            dx = evec[t, k1, 0] - evec[t, k2, 0]
            dy = evec[t, k1, 1] - evec[t, k2, 1]
            ux = evec[t, k1, 0] * il[t, k1] + evec[t, k2, 0] * il[t, k2]
            uy = evec[t, k1, 1] * il[t, k1] + evec[t, k2, 1] * il[t, k2]
            s += (K_WEIGHT * (table[ty, _K] * 0.25 * (dx * dx + dy * dy) + 0.5 * abs(ka[v]))
                  + table[ty, _G] * (ux * ux + uy * uy) + abs(gp[v]) * rinv)
        lt = w * s
        for k in range(3):
            lam_cell[tri[t, k]] += lt


@njit(error_model="numpy", nogil=True)
def centroids(tri, adj, ntri, n, dvec, area, out):
    """Centroid of each Voronoi cell relative to its centre (for Lloyd steps)."""
    for v in range(n):
        out[v, 0] = 0.0
        out[v, 1] = 0.0
    for t in range(ntri):
        for k in range(3):
            v = tri[t, k]
            a = adj[t, (k + 1) % 3]
            nn = a // 3
            kn = (a % 3 + 1) % 3
            x0 = dvec[t, k, 0]
            y0 = dvec[t, k, 1]
            x1 = dvec[nn, kn, 0]
            y1 = dvec[nn, kn, 1]
            cr = x0 * y1 - x1 * y0
            out[v, 0] += (x0 + x1) * cr
            out[v, 1] += (y0 + y1) * cr
    for v in range(n):
        out[v, 0] /= 6.0 * area[v]
        out[v, 1] /= 6.0 * area[v]


@njit(error_model="numpy", nogil=True)
def type_medians(values, ctype, n, ntypes, out):
    """Median of ``values[:n]`` over the cells of each type (NaN for an absent type)."""
    for ty in range(ntypes):
        m = 0
        for v in range(n):
            if ctype[v] == ty:
                m += 1
        if m == 0:
            out[ty] = np.nan
            continue
        buf = np.empty(m)
        m = 0
        for v in range(n):
            if ctype[v] == ty:
                buf[m] = values[v]
                m += 1
        out[ty] = np.median(buf)


@njit(error_model="numpy", nogil=True)
def bulk_stiffness(state, geom, n, table, ntypes):
    """The step-size guard's bulk stiffness in one compiled call: the largest over cell types of the median
    over that type's cells of :func:`local_stiffness`, and that type (0.0, 0 if no type has a finite one).
    ``state``, ``geom``: the records of state.py, the geometry current."""
    lam_cell = np.empty(n)
    local_stiffness(state.tri, 2 * n, n, state.ctype, table, geom.dvec, geom.evec, geom.il, geom.ka, geom.gp,
                    lam_cell)
    med = np.empty(ntypes)
    type_medians(lam_cell, state.ctype, n, ntypes, med)
    best = 0.0
    arg = 0
    for ty in range(ntypes):
        if np.isfinite(med[ty]) and med[ty] > best:
            best = med[ty]
            arg = ty
    return best, arg


@njit(error_model="numpy", nogil=True)
def type_summary(n, ctype, table, area, perim, out):
    """Per type: count, mean area, mean perimeter, mean p / sqrt(a), mean
    pressure -K (a - a0) - gamma p (p - p0) / (2 a).  ``out``: (ntypes, 5),
    means 0 for an absent type."""
    out[:, :] = 0.0
    for v in range(n):
        ty = ctype[v]
        a = area[v]
        p = perim[v]
        out[ty, 0] += 1.0
        out[ty, 1] += a
        out[ty, 2] += p
        out[ty, 3] += p / np.sqrt(a)
        out[ty, 4] += -table[ty, _K] * (a - table[ty, _A0]) - table[ty, _G] * p * (p - table[ty, _P0]) / (2.0 * a)
    for ty in range(out.shape[0]):
        if out[ty, 0] > 0:
            for j in range(1, 5):
                out[ty, j] /= out[ty, 0]
