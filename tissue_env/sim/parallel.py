"""Multi-threaded variants of the step's passes (numba ``parallel=True``).

Scatter passes (edge and force) split the triangles into ``NCHUNK`` fixed
chunks, each accumulating into its own buffer; the buffers are summed in a
fixed order.  So a parallel run is deterministic and independent of the
number of threads (it differs from the serial kernels only in the order of
floating-point sums, i.e. at round-off).  Each kernel here is compiled only
with ``parallel=True`` (a function cached in both flavours can load the
wrong machine code); ``displacement`` is the exception, a serial helper
inlined into ``move_par`` and into the serial ``euler._move``.
"""

import numba as nb

from ._jit import njit
from .mechanics import _circ, cell_coefficients, dual_edge, may_fail, triangle_force
from .params import COL
from .rng import normal_pair, rotate

NCHUNK = 4
_V0 = COL["v0"]


@njit(parallel=True, error_model="numpy")
def circ_par(pos, tri, off, ntri, Lx, Ly, dvec, flags):
    """Circumcentres; flags[t] = 1 for a non-positively oriented triangle.
    Returns the number of such triangles."""
    nbad = 0
    for t in nb.prange(ntri):
        d = _circ(pos, tri, off, t, Lx, Ly, dvec)
        b = 0 if d > 0.0 else 1
        flags[t] = b
        nbad += b
    return nbad


@njit(parallel=True, error_model="numpy")
def pretest_par(adj, ntri, dvec, tol, flags):
    """flags[t] bit j set when edge j of t (neighbour index below t) may fail.
    Returns the number of triangles flagged."""
    nflag = 0
    for t in nb.prange(ntri):
        lim = (dvec[t, 0, 0] ** 2 + dvec[t, 0, 1] ** 2) * (1.0 + tol)
        f = 0
        for j in range(3):
            if may_fail(t, j, adj, dvec, lim):
                f |= 1 << j
        flags[t] = f
        if f != 0:
            nflag += 1
    return nflag


@njit(parallel=True, error_model="numpy")
def edge_pass_par(tri, adj, ntri, n, dvec, evec, il, area, perim, abuf, pbuf):
    for c in nb.prange(NCHUNK):
        for v in range(n):
            abuf[c, v] = 0.0
            pbuf[c, v] = 0.0
        lo = (ntri * c) // NCHUNK
        hi = (ntri * (c + 1)) // NCHUNK
        for t in range(lo, hi):
            for j in range(3):
                a = adj[t, j]
                if a // 3 < t:
                    q, r, ln, aq, ar = dual_edge(t, j, a, tri, dvec, evec, il)
                    pbuf[c, q] += ln
                    pbuf[c, r] += ln
                    abuf[c, q] += aq
                    abuf[c, r] += ar
    for v in nb.prange(n):
        s = 0.0
        p = 0.0
        for c in range(NCHUNK):
            s += abuf[c, v]
            p += pbuf[c, v]
        area[v] = s
        perim[v] = p


@njit(parallel=True, error_model="numpy")
def force_pass_par(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force, fbuf):
    for c in nb.prange(NCHUNK):
        for v in range(n):
            fbuf[c, v, 0] = 0.0
            fbuf[c, v, 1] = 0.0
        lo = (ntri * c) // NCHUNK
        hi = (ntri * (c + 1)) // NCHUNK
        for t in range(lo, hi):
            fax, fay, fbx, fby, fcx, fcy = triangle_force(t, tri, dvec, evec, il, ka, gp, use_perim)
            a = tri[t, 0]
            b = tri[t, 1]
            cc = tri[t, 2]
            fbuf[c, a, 0] += fax
            fbuf[c, a, 1] += fay
            fbuf[c, b, 0] += fbx
            fbuf[c, b, 1] += fby
            fbuf[c, cc, 0] += fcx
            fbuf[c, cc, 1] += fcy
    for v in nb.prange(n):
        fx = 0.0
        fy = 0.0
        for c in range(NCHUNK):
            fx += fbuf[c, v, 0]
            fy += fbuf[c, v, 1]
        force[v, 0] = fx
        force[v, 1] = fy


@njit(inline="always", error_model="numpy")
def displacement(v, force, pol, ctype, table, dt, mu, use_motility):
    """Euler displacement of cell v: dt (mu F + v0 n)."""
    dx = dt * mu * force[v, 0]
    dy = dt * mu * force[v, 1]
    if use_motility:
        v0 = table[ctype[v], _V0]
        if v0 != 0.0:
            dx += dt * v0 * pol[v, 0]
            dy += dt * v0 * pol[v, 1]
    return dx, dy


@njit(parallel=True, error_model="numpy")
def move_par(n, pos, force, pol, ctype, table, dt, mu, use_motility, max_disp, bad):
    """Euler move; bad[v] = 1 where the displacement bound breaks (that cell
    is not moved).  Returns the number of such cells."""
    nbad = 0
    for v in nb.prange(n):
        dx, dy = displacement(v, force, pol, ctype, table, dt, mu, use_motility)
        if abs(dx) <= max_disp and abs(dy) <= max_disp:
            pos[v, 0] += dx
            pos[v, 1] += dy
            bad[v] = 0
        else:
            bad[v] = 1
            nbad += 1
    return nbad


@njit(parallel=True, error_model="numpy")
def coefficients_par(n, ctype, table, area, perim, ka, gp):
    for v in nb.prange(n):
        cell_coefficients(v, ctype, table, area, perim, ka, gp)


@njit(parallel=True, error_model="numpy")
def noise_par(n, pol, ctype, sq, key, gstep):
    for h in nb.prange((n + 1) // 2):
        i = 2 * h
        z1, z2 = normal_pair(key, gstep, h)
        rotate(pol, i, sq[ctype[i]] * z1)
        if i + 1 < n:
            rotate(pol, i + 1, sq[ctype[i + 1]] * z2)
