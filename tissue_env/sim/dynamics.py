"""Overdamped active dynamics: the compiled step loop and its step-size guard.

Euler-Maruyama for ``dr/dt = mu F + v0 n(theta)``, ``dtheta = sqrt(2 Dr dt) xi``.
One call runs many steps inside compiled code and returns to Python only when
it is done, when the triangulation needs a global rebuild, or when a step
breaks a bound (non-finite value, or a displacement above ``max_disp`` in one
step, the sign of an explicit step past its stability limit).
"""
import math

import numba as nb
import numpy as np

from .mechanics import _circ, coefficients, edge_pass, force_pass
from .params import COL
from .rng import normal_pair
from .triangulation import NEED_REBUILD, OK, lawson, wrap

BLOWUP = 2
_V0 = COL["v0"]
_DR = COL["Dr"]
WRAP_EVERY = 256


PRETEST_TOL = 1e-8  # relative slack of the circumcircle pre-test


@nb.njit(cache=True)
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
        r2 = dvec[t, 0, 0] ** 2 + dvec[t, 0, 1] ** 2
        lim = r2 * (1.0 + PRETEST_TOL)
        for j in range(3):
            a = adj[t, j]
            nn = a // 3
            if nn < t:
                m = a % 3
                m2 = (m + 2) % 3
                j1 = (j + 1) % 3
                x = dvec[nn, m2, 0] - dvec[nn, m, 0] - dvec[t, j1, 0]
                y = dvec[nn, m2, 1] - dvec[nn, m, 1] - dvec[t, j1, 1]
                if x * x + y * y < lim:
                    if sp < cap:
                        stack[sp] = 3 * t + j
                    sp += 1
    return sp, bad


@nb.njit(cache=True)
def ensure_delaunay(pos, tri, off, adj, cc, n, Lx, Ly, dvec, stack, touched, counts, max_flips):
    """Make the kept triangulation Delaunay for the current positions and
    leave fresh circumcentres in dvec.  The same routine runs at the start of
    every step and before any observable, so splitting a run into several
    calls gives bitwise the same trajectory.  Returns OK or NEED_REBUILD
    (reason in counts[2])."""
    ntri = 2 * n
    sp, bad = circ_and_pretest(pos, tri, off, adj, ntri, Lx, Ly, dvec, stack)
    if bad >= 0 or sp > stack.shape[0]:
        counts[2] = 3 if bad >= 0 else 4
        return NEED_REBUILD
    if sp > 0:
        counts[1] = 0
        st = lawson(pos, tri, off, adj, cc, Lx, Ly, stack, sp, touched, counts, max_flips)
        if st != OK:
            return st
        k = counts[1]
        if k > touched.shape[0]:
            for t in range(ntri):
                _circ(pos, tri, off, t, Lx, Ly, dvec)
        else:
            for i in range(k):
                _circ(pos, tri, off, touched[i], Lx, Ly, dvec)
    return OK


@nb.njit(cache=True)
def _forces(tri, adj, n, ctype, table, dvec, evec, il, area, perim, ka, gp, force, use_perim):
    ntri = 2 * n
    edge_pass(tri, adj, ntri, n, dvec, evec, il, area, perim)
    coefficients(n, ctype, table, area, perim, ka, gp)
    force_pass(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force)


@nb.njit(cache=True)
def _move(n, pos, force, ang, ctype, table, dt, mu, use_motility, max_disp):
    """Euler move; returns the first cell that breaks the displacement bound, or -1."""
    for v in range(n):
        dx = dt * mu * force[v, 0]
        dy = dt * mu * force[v, 1]
        if use_motility:
            v0 = table[ctype[v], _V0]
            if v0 != 0.0:
                dx += dt * v0 * math.cos(ang[v])
                dy += dt * v0 * math.sin(ang[v])
        if not (abs(dx) <= max_disp and abs(dy) <= max_disp):
            return v
        pos[v, 0] += dx
        pos[v, 1] += dy
    return -1


MAX_REFINE = 4  # an inverting step is retried as 2, 4, 8, 16 substeps


@nb.njit(cache=True)
def run_steps(n_steps, dt, mu, key, step0, pos, ang, ctype, table, tri, off, adj, cc, n, Lx, Ly,
              dvec, evec, il, area, perim, ka, gp, force, stack, touched, counts, shift,
              pos_prev, pos_euler, use_perim, use_motility, use_noise, max_disp, max_flips):
    """Advance up to ``n_steps``.  Returns ``(steps_done, status, cell)``.

    Each step: dual edges, areas, perimeters and forces on the (valid) kept
    triangulation; Euler move; Delaunay repair at the new positions (pre-test,
    exact test and Lawson flips); polarity noise.  A move that inverts a
    triangle (a near-coincident pair overshooting) is redone from the old
    positions as 2, 4, 8 or 16 substeps with the polarity held, counted in
    ``counts[3]``; only if that fails is a global rebuild requested, after
    the plain Euler step.  counts[0] accumulates flips.
    """
    ntri = 2 * n
    sq = np.empty(table.shape[0])
    for ty in range(table.shape[0]):
        sq[ty] = math.sqrt(2.0 * table[ty, _DR] * dt)
    st = ensure_delaunay(pos, tri, off, adj, cc, n, Lx, Ly, dvec, stack, touched, counts, max_flips)
    if st != OK:
        return 0, st, -1
    for s in range(n_steps):
        for v in range(n):
            pos_prev[v, 0] = pos[v, 0]
            pos_prev[v, 1] = pos[v, 1]
        _forces(tri, adj, n, ctype, table, dvec, evec, il, area, perim, ka, gp, force, use_perim)
        bad = _move(n, pos, force, ang, ctype, table, dt, mu, use_motility, max_disp)
        if bad >= 0:
            return s, BLOWUP, bad
        st = ensure_delaunay(pos, tri, off, adj, cc, n, Lx, Ly, dvec, stack, touched, counts, max_flips)
        if st != OK and counts[2] == 3:
            for v in range(n):
                pos_euler[v, 0] = pos[v, 0]
                pos_euler[v, 1] = pos[v, 1]
            k = 1
            for _ in range(MAX_REFINE):
                k *= 2
                for v in range(n):
                    pos[v, 0] = pos_prev[v, 0]
                    pos[v, 1] = pos_prev[v, 1]
                st = ensure_delaunay(pos, tri, off, adj, cc, n, Lx, Ly, dvec, stack, touched, counts, max_flips)
                if st != OK:
                    break
                for _j in range(k):
                    _forces(tri, adj, n, ctype, table, dvec, evec, il, area, perim, ka, gp, force, use_perim)
                    bad = _move(n, pos, force, ang, ctype, table, dt / k, mu, use_motility, max_disp)
                    if bad >= 0:
                        return s, BLOWUP, bad
                    st = ensure_delaunay(pos, tri, off, adj, cc, n, Lx, Ly, dvec, stack, touched, counts,
                                         max_flips)
                    if st != OK:
                        break
                if st == OK:
                    counts[3] += 1
                    break
            if st != OK:
                for v in range(n):
                    pos[v, 0] = pos_euler[v, 0]
                    pos[v, 1] = pos_euler[v, 1]
        if use_noise:
            gstep = step0 + s
            for i in range(0, n, 2):
                z1, z2 = normal_pair(key, gstep, i >> 1)
                ang[i] += sq[ctype[i]] * z1
                if i + 1 < n:
                    ang[i + 1] += sq[ctype[i + 1]] * z2
        if st != OK:
            return s + 1, st, -1
        if (step0 + s + 1) % WRAP_EVERY == 0:
            wrap(pos, tri, off, n, ntri, Lx, Ly, shift)
            for t in range(ntri):
                _circ(pos, tri, off, t, Lx, Ly, dvec)
    return n_steps, OK, -1


# Step-size guard -----------------------------------------------------------
#
# Forward Euler on dr/dt = -mu grad E is linearly stable while
# dt < 2 / (mu lambda_max), lambda_max the largest Hessian eigenvalue.  The
# guard uses GUARD_SCALE * mechanics.local_stiffness (a per-cell sum over the
# cell's Voronoi vertices of |dh/dr|^2 times the energy's curvature in h).
# GUARD_SCALE is calibrated against power iteration on the Hessian
# (Tissue.hessian_lambda_max) by scripts/calibrate_guard.py; the test suite
# checks estimate >= measured on fresh configurations.
GUARD_SCALE = 0.8
