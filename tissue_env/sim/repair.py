"""Delaunay upkeep of the kept triangulation at new positions: circumcentres, a cheap pre-test of every
edge, the exact in-circle test and Lawson flips on the edges that may fail (:func:`ensure_delaunay`, run at
the start of every step and before any observable).  ``par`` is None or the threaded passes' buffers, as
in :mod:`.dynamics` (whose docstring explains the None/tuple specializations)."""
from ._jit import njit
from .codes import C_REASON, C_TOUCHED, NEED_REBUILD, OK, R_INVERTED, R_PRETEST_OVERFLOW
from .mechanics import _circ, compute_all, may_fail
from .parallel import circ_par, pretest_par
from .triangulation import lawson

PRETEST_TOL = 1e-8  # relative slack of the circumcircle pre-test


@njit(error_model="numpy", nogil=True)
def circ_and_pretest(pos, tri, off, adj, ntri, Lx, Ly, dvec, stack):
    """Circumcentres of all triangles, and a cheap in-circle pre-test of every
    edge from the circumcentres just computed: an edge whose far vertex is
    inside (or within PRETEST_TOL of) the circumcircle is pushed on the stack
    for the exact predicate.  Returns (number pushed, first inverted triangle)."""
    sp = 0
    cap = stack.shape[0]
    bad = -1
    for t in range(ntri):
        d = _circ(pos, tri, off, t, Lx, Ly, dvec)
        if not d > 0.0 and bad < 0:
            bad = t
        lim = (dvec[t, 0, 0] ** 2 + dvec[t, 0, 1] ** 2) * (1.0 + PRETEST_TOL)
        for j in range(3):
            if may_fail(t, j, adj, dvec, lim):
                if sp < cap:
                    stack[sp] = 3 * t + j
                sp += 1
    return sp, bad


@njit(error_model="numpy", nogil=True)
def circ_and_pretest_par(pos, tri, off, adj, ntri, Lx, Ly, dvec, stack, flags):
    """:func:`circ_and_pretest` with the threaded passes (same result)."""
    bad = -1
    if circ_par(pos, tri, off, ntri, Lx, Ly, dvec, flags) > 0:
        for t in range(ntri):
            if flags[t] != 0:
                bad = t
                break
    sp = 0
    if bad < 0 and pretest_par(adj, ntri, dvec, PRETEST_TOL, flags) > 0:
        cap = stack.shape[0]
        for t in range(ntri):
            f = flags[t]
            if f != 0:
                for j in range(3):
                    if f & (1 << j):
                        if sp < cap:
                            stack[sp] = 3 * t + j
                        sp += 1
    return sp, bad


@njit(error_model="numpy", nogil=True)
def ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par):
    """Make the kept triangulation Delaunay for the current positions and
    leave fresh circumcentres in dvec.  The same routine runs at the start of
    every step and before any observable, so splitting a run into several
    calls gives bitwise the same trajectory.  Returns OK or NEED_REBUILD
    (reason in counts[C_REASON]).  ``par``: None, or the threaded buffers to use the
    threaded pre-test (same result; module docstring).  Arrays: the records of state.py."""
    pos, tri, off, adj, cc = state.pos, state.tri, state.off, state.adj, state.cc
    dvec, stack, touched, counts = geom.dvec, work.stack, work.touched, work.counts
    ntri = 2 * n
    if par is None:
        sp, bad = circ_and_pretest(pos, tri, off, adj, ntri, Lx, Ly, dvec, stack)
    else:
        sp, bad = circ_and_pretest_par(pos, tri, off, adj, ntri, Lx, Ly, dvec, stack, par[0])
    if bad >= 0 or sp > stack.shape[0]:
        counts[C_REASON] = R_INVERTED if bad >= 0 else R_PRETEST_OVERFLOW
        return NEED_REBUILD
    if sp > 0:
        counts[C_TOUCHED] = 0
        st = lawson(pos, tri, off, adj, cc, Lx, Ly, stack, sp, touched, counts, max_flips)
        if st != OK:
            return st
        refresh_touched(pos, tri, off, ntri, Lx, Ly, dvec, touched, counts)
    return OK


@njit(error_model="numpy", nogil=True)
def refresh_touched(pos, tri, off, ntri, Lx, Ly, dvec, touched, counts):
    """Circumcentres of the triangles the last Lawson pass flipped."""
    k = counts[C_TOUCHED]
    if k > touched.shape[0]:
        for t in range(ntri):
            _circ(pos, tri, off, t, Lx, Ly, dvec)
    else:
        for i in range(k):
            _circ(pos, tri, off, touched[i], Lx, Ly, dvec)


@njit(error_model="numpy", nogil=True)
def refresh_geometry(state, geom, work, n, table, Lx, Ly, use_perim, max_flips):
    """What an observable or the guard needs before it reads the geometry, in one compiled call:
    :func:`ensure_delaunay` (one thread), then the areas, perimeters and forces
    (:func:`~.mechanics.compute_all`).  Returns ``(status, bad)``: the repair's status (NEED_REBUILD: reason
    in counts[C_REASON], the geometry not computed), and the first badly oriented triangle (-1 if none)."""
    st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, None)
    if st != OK:
        return st, -1
    return OK, compute_all(state, geom, n, table, Lx, Ly, use_perim)
