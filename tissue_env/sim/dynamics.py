"""Overdamped active dynamics: the compiled step loop and its step-size guard.

Euler-Maruyama for ``dr/dt = mu F + v0 n(theta)``, ``dtheta = sqrt(2 Dr dt) xi``.
One call runs many steps inside compiled code and returns to Python only when
it is done, when the triangulation needs a global rebuild, or when a step
breaks a bound (non-finite value, or a displacement above ``max_disp`` in one
step, the sign of an explicit step past its stability limit).

Compiled per scene.  numba type-infers and compiles every function a kernel
calls when the kernel compiles, whether or not the call can run, so a single
``par`` flag would compile the threaded passes (parallel.py) for every tissue,
and a ``growth_on`` flag the growth kernels (growth.py) for every scene.  Here
the options are arguments that are either ``None`` or a tuple:

* ``par``: None (one thread) or ``(flags, abuf, pbuf, fbuf)``, the threaded
  passes' buffers;
* ``growth`` (:func:`run_steps` only): None or the tuple of growth parameters
  and buffers (:data:`GROWTH_FIELDS`).

numba prunes a branch on ``arg is None`` / ``arg is not None`` before type
inference when ``arg``'s type is ``none`` (its dead-branch pruning of
arguments), so a call with ``par=None`` never types or compiles a ``*_par``
kernel and one with ``growth=None`` never a growth kernel; each combination is
its own specialization of the same source, compiled (and cached) on first use.
Every function here tests ``par`` / ``growth`` only in that form, directly on
the argument (never reassigned, never inside ``and``/``or``), which is the form
the pruning recognises.  The threaded specialization keeps both branches (a
tuple type cannot be pruned on), so it also compiles the serial kernels.
tests/test_cold_start.py checks what a scene compiles.  The floating-point
operations and their order are those of the single driver this replaced
(tests/test_bitwise.py: trajectories bitwise equal to ones recorded from it).
"""
import math
from collections import namedtuple

import numpy as np

from ._jit import njit
from .mechanics import _circ, coefficients, edge_pass, force_pass
from .params import COL
from .rng import normal_pair, rotate
from .parallel import (displacement, coefficients_par, edge_pass_par, force_pass_par, move_par, noise_par)
from .codes import (BLOWUP, C_ADAPTIVE_STEPS, C_ADAPTIVE_SUBSTEPS, C_REASON, C_REFINED, C_STEP_FLIPS,  # noqa: F401
                    C_TOUCHED, C_TRACKED, EVENT_REASON, NEED_GROW, NEED_REBUILD, OK, R_FLIP_BUDGET, R_INVERTED,
                    R_PRETEST_OVERFLOW, R_STILL_INVERTING, TOO_FEW, TOO_MANY, TOO_MANY_EVENTS)
from .growth import apply_events, rates, sample_bernoulli, sample_exact
from .repair import ensure_delaunay
from .triangulation import wrap
_DR = COL["Dr"]
WRAP_EVERY = 256


@njit(error_model="numpy", nogil=True)
def _forces(state, geom, n, table, use_perim, par):
    """Dual edges, areas and perimeters, the energy's coefficients, forces (``par``: module docstring)."""
    tri, adj, ctype = state.tri, state.adj, state.ctype
    dvec, evec, il, area, perim, ka, gp, force = geom.dvec, geom.evec, geom.il, geom.area, geom.perim, geom.ka, \
        geom.gp, geom.force
    ntri = 2 * n
    if par is None:
        edge_pass(tri, adj, ntri, n, dvec, evec, il, area, perim)
        coefficients(n, ctype, table, area, perim, ka, gp)
        force_pass(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force)
    else:
        edge_pass_par(tri, adj, ntri, n, dvec, evec, il, area, perim, par[1], par[2])
        coefficients_par(n, ctype, table, area, perim, ka, gp)
        force_pass_par(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force, par[3])


@njit(error_model="numpy", nogil=True)
def _move(state, geom, n, table, dt, mu, use_motility, max_disp, par):
    """Euler move; returns the first cell that breaks the displacement bound, or -1."""
    pos, pol, ctype, force = state.pos, state.pol, state.ctype, geom.force
    if par is not None:
        flags = par[0]
        if move_par(n, pos, force, pol, ctype, table, dt, mu, use_motility, max_disp, flags) > 0:
            for v in range(n):
                if flags[v] != 0:
                    return v
        return -1
    for v in range(n):
        dx, dy = displacement(v, force, pol, ctype, table, dt, mu, use_motility)
        if not (abs(dx) <= max_disp and abs(dy) <= max_disp):
            return v
        pos[v, 0] += dx
        pos[v, 1] += dy
    return -1


@njit(error_model="numpy", nogil=True)
def noise(n, pol, ctype, sq, key, gstep):
    """Polarity diffusion theta += sqrt(2 Dr dt) xi (xi from the counter-based
    RNG), applied to the unit vector n = (cos theta, sin theta) as a rotation.

    The threaded pass (parallel.noise_par) repeats this five-line body on purpose: one shared body, inlined
    or called, made the whole step loop 5-7 % slower (python -m studies.speed.step_ab, 5 rounds: 688 vs 650 and
    711 vs 676 us per step(50) at 100 cells), an effect on the compiled loop, not on the noise itself."""
    for i in range(0, n, 2):
        z1, z2 = normal_pair(key, gstep, i >> 1)
        rotate(pol, i, sq[ctype[i]] * z1)
        if i + 1 < n:
            rotate(pol, i + 1, sq[ctype[i + 1]] * z2)


MAX_REFINE = 10  # a step past the displacement bound is retried as 2, 4, ..., 1024 substeps
FLIP_BUDGET_PER_CELL = 10   # default flip budget of one step: this many flips per cell ...
FLIP_BUDGET_BASE = 1000     # ... plus this many (Tissue.step's max_flips sets another)
MAX_ADAPTIVE = 20_000  # substeps of one adaptive step (bounded work); beyond: a global rebuild, as before
ADAPT_SAFETY = 0.5     # an adaptive substep goes this fraction of the way to the first triangle inversion


@njit(error_model="numpy", nogil=True)
def inversion_time(pos, tri, off, ntri, Lx, Ly, vel):
    """Smallest tau > 0 at which some triangle of the kept triangulation, its corners moving by tau * vel,
    has zero signed area (inf if none).  The move is linear in tau, so its doubled area is the quadratic
    a0 + a1 tau + a2 tau^2 exactly (a0 > 0 for a valid triangulation)."""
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


MAX_TRACK = 64       # checkpoints of one tracked repair (beyond: the refined step, as before)
TRACK_SAFETY = 0.5   # a checkpoint goes this fraction of the way to the first triangle inversion


@njit(error_model="numpy", nogil=True)
def tracked_repair(state, geom, work, n, Lx, Ly, max_flips, par, prev, end, vel):
    """Delaunay repair of a move from ``prev`` to ``end`` (the kept triangulation Delaunay at ``prev``) that
    inverted a triangle, so that flips at ``end`` alone cannot repair it.  The cells are taken along the
    straight lines of the move and the triangulation is repaired by flips at checkpoints, each placed
    ``TRACK_SAFETY`` of the way to the first inversion of the current triangulation (:func:`inversion_time`,
    exact for linear motion; a checkpoint that still inverts, by round-off, is halved), the last one at
    ``end`` exactly.  The move itself is not changed: no force is recomputed, the step is the same Euler
    step, only its repair follows the path (kinetic Delaunay).  ``vel``: an (n, 2) buffer.

    Returns OK with the positions at ``end`` and fresh circumcentres; or the repair's status (its reason in
    counts[C_REASON]; R_INVERTED after ``MAX_TRACK`` checkpoints), the positions at the last good checkpoint
    and the triangulation valid there."""
    pos, tri, off, counts = state.pos, state.tri, state.off, work.counts
    ntri = 2 * n
    for v in range(n):
        vel[v, 0] = end[v, 0] - prev[v, 0]
        vel[v, 1] = end[v, 1] - prev[v, 1]
        pos[v, 0] = prev[v, 0]
        pos[v, 1] = prev[v, 1]
    s = 0.0
    h = 1.0
    for _ in range(MAX_TRACK):
        rem = 1.0 - s
        if h >= rem:  # a fresh leg: up to the checkpoint before the first inversion, or to the end
            tau = inversion_time(pos, tri, off, ntri, Lx, Ly, vel)
            h = rem if tau > rem else TRACK_SAFETY * tau
        final = not h < rem
        if final:
            for v in range(n):
                pos[v, 0] = end[v, 0]
                pos[v, 1] = end[v, 1]
        else:
            f = s + h
            for v in range(n):
                pos[v, 0] = prev[v, 0] + f * vel[v, 0]
                pos[v, 1] = prev[v, 1] + f * vel[v, 1]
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
            for v in range(n):
                pos[v, 0] = prev[v, 0] + s * vel[v, 0]
                pos[v, 1] = prev[v, 1] + s * vel[v, 1]
    counts[C_REASON] = R_INVERTED
    return NEED_REBUILD


@njit(error_model="numpy", nogil=True)
def adaptive_step(n, table, cfg, state, geom, work, par, max_sub):
    """One step of length dt as substeps that the kept triangulation can follow.

    Starts from a valid Delaunay triangulation with fresh circumcentres.  Each
    substep takes the forces at its start and moves ``ADAPT_SAFETY`` of the
    way to the first triangle inversion (:func:`inversion_time`), at most half
    the displacement bound, then repairs Delaunay by flips; a substep that
    still inverts (round-off) is halved and redone.  Polarity is held.
    Returns OK, or NEED_REBUILD (counts[C_REASON] = R_STILL_INVERTING: more than ``max_sub``
    substeps; or the flip repair's reason) with a valid state at the last
    good substep.  counts[C_ADAPTIVE_SUBSTEPS] accumulates substeps.  Arrays: the records of state.py;
    ``cfg``: the :data:`StepSettings` (its ``dt`` is the step's length)."""
    dt, mu, Lx, Ly, max_disp, max_flips = cfg.dt, cfg.mu, cfg.Lx, cfg.Ly, cfg.max_disp, cfg.max_flips
    use_perim, use_motility = cfg.use_perim, cfg.use_motility
    pos, pol, ctype, tri, off = state.pos, state.pol, state.ctype, state.tri, state.off
    force, counts = geom.force, work.counts
    ntri = 2 * n
    vel = np.empty((n, 2))
    start = np.empty((n, 2))
    t_done = 0.0
    nsub = 0
    while t_done < dt:
        _forces(state, geom, n, table, use_perim, par)
        vmax = 0.0
        for v in range(n):
            ux, uy = displacement(v, force, pol, ctype, table, 1.0, mu, use_motility)
            vel[v, 0] = ux
            vel[v, 1] = uy
            sp = math.sqrt(ux * ux + uy * uy)
            if not sp <= vmax:
                vmax = sp
        rem = dt - t_done
        tau = ADAPT_SAFETY * inversion_time(pos, tri, off, ntri, Lx, Ly, vel)
        if vmax * tau > 0.5 * max_disp:
            tau = 0.5 * max_disp / vmax
        last = False
        if not tau < rem:
            tau = rem
            last = True
        for v in range(n):
            start[v, 0] = pos[v, 0]
            start[v, 1] = pos[v, 1]
        while True:
            nsub += 1
            if nsub > max_sub or not tau > 0.0:
                counts[C_ADAPTIVE_SUBSTEPS] += nsub
                counts[C_REASON] = R_STILL_INVERTING
                return NEED_REBUILD
            bad = _move(state, geom, n, table, tau, mu, use_motility, max_disp, par)
            if bad < 0:
                st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
                if st == OK:
                    break
                if counts[C_REASON] != R_INVERTED:  # a flip failed: the caller rebuilds from these positions
                    counts[C_ADAPTIVE_SUBSTEPS] += nsub
                    return st
            for v in range(n):
                pos[v, 0] = start[v, 0]
                pos[v, 1] = start[v, 1]
            tau *= 0.5
            last = False
        t_done = dt if last else t_done + tau
    counts[C_ADAPTIVE_SUBSTEPS] += nsub
    return OK



@njit(error_model="numpy", nogil=True)
def _back_to(src, state, kept, n):
    """The start of a retry: positions from ``src``, the triangulation from ``kept`` (copies of the rows in
    use of tri, off, adj, cc)."""
    pos = state.pos
    for v in range(n):
        pos[v, 0] = src[v, 0]
        pos[v, 1] = src[v, 1]
    ntri = 2 * n
    state.tri[:ntri] = kept[0]
    state.off[:ntri] = kept[1]
    state.adj[:ntri] = kept[2]
    state.cc[:n] = kept[3]


@njit(error_model="numpy", nogil=True)
def _over_budget(st, counts):
    """The repair stopped on the step's flip budget (the driver raises; nothing else is tried)."""
    return st == NEED_REBUILD and counts[C_REASON] == R_FLIP_BUDGET


@njit(error_model="numpy", nogil=True)
def _mech_step(key, gstep, sq, table, n, cfg, state, geom, work, par):
    """One step of the mechanics (everything in a step but growth and the periodic wrap): forces, Euler move,
    Delaunay repair (tracked along the move when the move inverted a triangle), the refined and adaptive
    rescues, polarity noise (step ``gstep``).  Returns ``(status, cell)``: OK or NEED_REBUILD after the noise;
    NEED_REBUILD with R_FLIP_BUDGET, or BLOWUP with the offending cell, before it (the caller reports the step
    as not done).  See :func:`run_steps`."""
    dt, mu, Lx, Ly, max_disp, max_flips = cfg.dt, cfg.mu, cfg.Lx, cfg.Ly, cfg.max_disp, cfg.max_flips
    use_perim, use_motility, use_noise, adaptive = cfg.use_perim, cfg.use_motility, cfg.use_noise, cfg.adaptive
    pos, pol, ctype, tri, off, adj, cc = state.pos, state.pol, state.ctype, state.tri, state.off, state.adj, state.cc
    pos_prev, pos_euler, counts = geom.pos_prev, geom.pos_euler, work.counts
    ntri = 2 * n
    for v in range(n):
        pos_prev[v, 0] = pos[v, 0]
        pos_prev[v, 1] = pos[v, 1]
    _forces(state, geom, n, table, use_perim, par)
    bad = _move(state, geom, n, table, dt, mu, use_motility, max_disp, par)
    if bad >= 0:
        rescue = True
        st = BLOWUP
    else:
        st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
        if _over_budget(st, counts):
            return st, -1
        rescue = st != OK and counts[C_REASON] == R_INVERTED
        if rescue:
            for v in range(n):
                pos_euler[v, 0] = pos[v, 0]
                pos_euler[v, 1] = pos[v, 1]
    partial = False
    if rescue:
        first_bad = bad
        # the kept triangulation, valid at the old positions (rare path: copies are fine)
        kept = (tri[:ntri].copy(), off[:ntri].copy(), adj[:ntri].copy(), cc[:n].copy())
        sub_prev = np.empty((n, 2))
        sub_end = np.empty((n, 2))
        vel = np.empty((n, 2))
        refine = True
        if bad < 0:
            # the Euler move is within its bound but inverted a triangle: the same move, its repair tracked
            # along it (before, the step was redone as 2, 4, ... substeps, each repaired: an edge at its flip
            # point then flipped back and forth at every substep)
            st = tracked_repair(state, geom, work, n, Lx, Ly, max_flips, par, pos_prev, pos_euler, vel)
            if st == OK:
                counts[C_TRACKED] += 1
                refine = False
            elif _over_budget(st, counts):
                return st, -1
            elif counts[C_REASON] != R_INVERTED:  # a flip failed: rebuild at the Euler positions
                _back_to(pos_euler, state, kept, n)
                refine = False
        if refine:
            k = 1
            for _ in range(MAX_REFINE):
                k *= 2
                _back_to(pos_prev, state, kept, n)
                st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
                if st != OK:
                    break
                # the finest level accepts any finite move below a quarter box (what an
                # unguarded Euler code does); coarser levels keep the one-spacing bound
                lim = max_disp if k < (1 << MAX_REFINE) else 0.25 * min(Lx, Ly)
                for _j in range(k):
                    _forces(state, geom, n, table, use_perim, par)
                    for v in range(n):
                        sub_prev[v, 0] = pos[v, 0]
                        sub_prev[v, 1] = pos[v, 1]
                    bad = _move(state, geom, n, table, dt / k, mu, use_motility, lim, par)
                    if bad >= 0:
                        st = BLOWUP
                        break
                    st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
                    if st != OK and counts[C_REASON] == R_INVERTED:  # a substep inverted: tracked, as above
                        for v in range(n):
                            sub_end[v, 0] = pos[v, 0]
                            sub_end[v, 1] = pos[v, 1]
                        st = tracked_repair(state, geom, work, n, Lx, Ly, max_flips, par, sub_prev, sub_end, vel)
                    if st != OK:
                        if _over_budget(st, counts):
                            return st, -1
                        if k == (1 << MAX_REFINE) and counts[C_REASON] == R_INVERTED:
                            # still inverting at the finest level: end the step here
                            # (mechanics advanced by (j+1)/k of dt) and rebuild
                            partial = True
                        break
                if st == OK or partial:
                    counts[C_REFINED] += 1
                    break
            if _over_budget(st, counts):
                return st, -1
            if partial and adaptive:
                # still inverting at 1024 uniform substeps: redo the step with substeps sized to what the kept
                # triangulation can follow (only here, so every step that succeeded before is unchanged)
                _back_to(pos_prev, state, kept, n)
                st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
                if st == OK:
                    st = adaptive_step(n, table, cfg, state, geom, work, par, MAX_ADAPTIVE)
                if st == OK:
                    counts[C_ADAPTIVE_STEPS] += 1
                    partial = False
                elif _over_budget(st, counts):
                    return st, -1
            elif partial:
                counts[C_REASON] = R_STILL_INVERTING
                st = NEED_REBUILD
            elif st != OK:
                if first_bad >= 0 or st == BLOWUP:
                    return BLOWUP, first_bad if first_bad >= 0 else bad
                _back_to(pos_euler, state, kept, n)
                st = NEED_REBUILD
    if use_noise:
        if par is None:
            noise(n, pol, ctype, sq, key, gstep)
        else:
            noise_par(n, pol, ctype, sq, key, gstep)
    return st, -1


# run_steps' settings of one call (driver.py builds them; numba reads a named tuple's fields by name at no cost)
StepSettings = namedtuple("StepSettings", ("dt", "mu", "Lx", "Ly", "max_disp", "max_flips", "use_perim",
                                           "use_motility", "use_noise", "adaptive"))


# run_steps' ``growth`` tuple, in this order (tissue.py builds it)
GROWTH_FIELDS = ("law", "P_h", "sampler", "div_dist", "min_cells", "max_cells", "rb", "rd", "vrb", "vrd", "ev_kind",
                 "ev_cell", "dead", "mut")


@njit(error_model="numpy", nogil=True)
def _growth_step(key, gstep, table, n, cfg, state, geom, work, par, growth):
    """Births and deaths of step ``gstep`` (rates at the step's start geometry), applied with local insertions
    and removals, then the triangulation's repair.  Returns ``(status, cell, n)``: OK to go on, else the status
    :func:`run_steps` reports (``cell``: the number of events for TOO_MANY_EVENTS)."""
    dt, Lx, Ly, max_flips = cfg.dt, cfg.Lx, cfg.Ly, cfg.max_flips
    (law, P_h, sampler, _div_dist, min_cells, max_cells, rb, rd, vrb, vrd, ev_kind, ev_cell, _dead,
     _mut) = growth
    pos, ctype = state.pos, state.ctype
    area, perim, counts = geom.area, geom.perim, work.counts
    cap_cells = pos.shape[0]
    tot = rates(n, ctype, table, area, perim, law, P_h, rb, rd)
    if tot > 0.0:
        if sampler == 0:
            m = sample_bernoulli(n, rb, rd, dt, key, gstep, ev_kind, ev_cell)
        else:
            m = sample_exact(n, rb, rd, dt, key, gstep, ev_kind, ev_cell, vrb, vrd)
        nb_ = 0
        for e in range(min(m, ev_kind.shape[0])):
            if ev_kind[e] == 1:
                nb_ += 1
        if m > ev_kind.shape[0] or n + nb_ + 1 > cap_cells:
            return TOO_MANY_EVENTS, m, n
        if m > 0:
            n, st = apply_events(m, state, geom, work, n, Lx, Ly, key, gstep, max_flips, growth)
            if st == TOO_FEW:
                return TOO_FEW, -1, n
            if st == OK:
                st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
            if st != OK:
                counts[C_REASON] += EVENT_REASON  # raised by the division/death updates
                return st, -1, n
    if n > max_cells:
        return TOO_MANY, -1, n
    if n < min_cells:
        return TOO_FEW, -1, n
    return OK, -1, n


@njit(error_model="numpy", nogil=True)  # nogil: tissues can step in parallel threads
def run_steps(n_steps, key, step0, n, table, cfg, state, geom, work, par, growth):
    """Advance up to ``n_steps``.  Returns ``(steps_done, status, cell, n)``.

    The arrays come as the records of state.py (``state``: StateRecord, ``geom``: GeometryRecord, ``work``:
    ScratchRecord), read here by field name; ``table`` is the parameter table (params.COL), ``n`` the cells
    in use, ``key``/``step0`` the noise stream and its counter; ``cfg`` the call's :data:`StepSettings`: the
    step ``dt``, mobility ``mu``, box ``Lx``/``Ly``, ``max_disp`` (bound on a step's move, in mean spacings at
    the call's starting ``n``: converted here to a length, and ``max_flips``, the flip budget of one step,
    0 for the default ``FLIP_BUDGET_PER_CELL n + FLIP_BUDGET_BASE``), ``use_*`` (off: the terms no type has) and
    ``adaptive``.

    A call that completes all ``n_steps`` ends with the geometry arrays current (the serial kernels of
    ``mechanics.compute_all``, whatever ``par``), which the driver marks valid.

    Each step (:func:`_mech_step`): dual edges, areas, perimeters and forces on the (valid) kept
    triangulation; Euler move; Delaunay repair at the new positions (pre-test,
    exact test and Lawson flips); polarity noise.  A move that inverts a
    triangle is kept and its repair tracked along it (:func:`tracked_repair`,
    counted in ``counts[C_TRACKED]``).  A move that breaks the displacement
    bound (a near-coincident pair overshooting), or whose tracked repair fails,
    is redone from the old positions as 2, 4, ..., 1024 substeps (each repaired
    the same way) with the polarity held, counted in ``counts[C_REFINED]``; if
    that fails, an inversion falls back to the plain Euler step and a global
    rebuild, a displacement still above the bound is reported as BLOWUP.
    counts[C_FLIPS] accumulates flips; the flips of one step (all its repairs,
    counts[C_STEP_FLIPS]) above ``max_flips`` end the call with NEED_REBUILD and
    reason R_FLIP_BUDGET, which the driver raises as an error.
    With ``adaptive``, a step still inverting at 1024 substeps is redone by
    :func:`adaptive_step` (counted in counts[C_ADAPTIVE_STEPS], its substeps in counts[C_ADAPTIVE_SUBSTEPS])
    before falling back to a global rebuild.

    ``par``: None (one thread) or the threaded passes' buffers ``(flags, abuf, pbuf, fbuf)``.
    ``growth``: None, or the tuple :data:`GROWTH_FIELDS`: then after the polarity noise each step
    samples births and deaths from the rates at the step's start geometry (growth.py), applies
    them with local insertions and removals, and repairs the triangulation (:func:`_growth_step`).
    The arrays need room for ``n + n // 8 + 16`` cells at every step start
    (else NEED_GROW is returned before the step).  ``mut`` (one row per cell
    type: target type or -1, probability) mutates the new daughter of a
    division (growth.py).  Each (par, growth) combination of None / tuple is compiled on its own
    (module docstring).
    """
    dt, Lx, Ly = cfg.dt, cfg.Lx, cfg.Ly
    # the call's bounds from its starting cell number: a move of max_disp mean spacings; the flip budget of one
    # step (all its repairs), cfg.max_flips if set, else FLIP_BUDGET_PER_CELL n + FLIP_BUDGET_BASE
    max_flips = cfg.max_flips if cfg.max_flips > 0 else FLIP_BUDGET_PER_CELL * n + FLIP_BUDGET_BASE
    cfg = StepSettings(dt, cfg.mu, Lx, Ly, cfg.max_disp * math.sqrt(Lx * Ly / n), max_flips, cfg.use_perim,
                       cfg.use_motility, cfg.use_noise, cfg.adaptive)
    pos, pol, tri, off = state.pos, state.pol, state.tri, state.off
    dvec, shift = geom.dvec, geom.shift
    cap_cells = pos.shape[0]
    sq = np.empty(table.shape[0])
    for ty in range(table.shape[0]):
        sq[ty] = math.sqrt(2.0 * table[ty, _DR] * dt)
    st = ensure_delaunay(state, geom, work, n, Lx, Ly, max_flips, par)
    if st != OK:
        return 0, st, -1, n
    for s in range(n_steps):
        if growth is not None:
            if n + n // 8 + 16 > cap_cells:
                return s, NEED_GROW, -1, n
        work.counts[C_STEP_FLIPS] = 0
        st, cell = _mech_step(key, step0 + s, sq, table, n, cfg, state, geom, work, par)
        if st == BLOWUP:
            return s, BLOWUP, cell, n
        if st != OK:
            return s + 1, st, -1, n
        if growth is not None:
            st, cell, n = _growth_step(key, step0 + s, table, n, cfg, state, geom, work, par, growth)
            if st != OK:
                return s + 1, st, cell, n
        if (step0 + s + 1) % WRAP_EVERY == 0:
            ntri = 2 * n
            wrap(pos, tri, off, n, ntri, Lx, Ly, shift)
            for v in range(n):  # keep |pol| = 1 against round-off drift
                r = 1.0 / math.sqrt(pol[v, 0] ** 2 + pol[v, 1] ** 2)
                pol[v, 0] *= r
                pol[v, 1] *= r
            for t in range(ntri):
                _circ(pos, tri, off, t, Lx, Ly, dvec)
    # leave the geometry (areas, perimeters, coefficients, forces) current at the final positions, with the
    # one-thread kernels an observable uses (the circumcentres are fresh from the last repair): the driver
    # marks it valid, so the guard and observables that follow need no compiled call of their own for it
    _forces(state, geom, n, table, cfg.use_perim, None)
    return n_steps, OK, -1, n


# Step-size guard -----------------------------------------------------------
#
# Forward Euler on dr/dt = -mu grad E is linearly stable while
# dt < 2 / (mu lambda_max), lambda_max the largest Hessian eigenvalue.  The
# guard uses GUARD_SCALE * mechanics.local_stiffness (a per-cell sum over the
# cell's Voronoi vertices of |dh/dr|^2 times the energy's curvature in h).
# GUARD_SCALE is calibrated against power iteration on the Hessian
# (Tissue.hessian_lambda_max) by python -m studies.numerics.calibrate_guard; the test suite
# checks estimate >= measured on fresh configurations.
GUARD_SCALE = 0.8
