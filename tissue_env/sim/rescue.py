"""The rescues of a step whose Euler move the kept triangulation cannot follow by flips at its end.

:func:`rescue_step` runs them in order (:func:`.dynamics._mech_step` calls it): the same move with its repair
tracked along it (:func:`.tracking.tracked_repair`); the step redone from the old positions as 2, 4, ..., 1024 uniform
substeps (:func:`_refine`); with ``adaptive``, substeps sized to what the triangulation can follow
(:func:`adaptive_step`); else a global rebuild or a blow-up (:func:`_settle`).

The named steps are ``inline="always"``: numba inlines them into their caller's IR, so the compiled step is
the one the single function they came from compiled to (the same floating-point operations, in the same
order: tests/test_bitwise.py).  None of them tests ``par``; they hand it on to the kernels that do
(:mod:`.euler`, :func:`.repair.ensure_delaunay`), as :mod:`.dynamics`' module docstring requires.
"""
import math

import numpy as np

from ._jit import njit
from .codes import (
    BLOWUP,
    C_ADAPTIVE_STEPS,
    C_ADAPTIVE_SUBSTEPS,
    C_REASON,
    C_REFINED,
    C_TRACKED,
    NEED_REBUILD,
    OK,
    R_FLIP_BUDGET,
    R_INVERTED,
    R_STILL_INVERTING,
)
from .euler import _forces, _move
from .parallel import displacement
from .repair import ensure_delaunay
from .tracking import copy_rows, inversion_time, tracked_repair

MAX_REFINE = 10  # a step past the displacement bound is retried as 2, 4, ..., 1024 substeps
MAX_ADAPTIVE = 20_000  # substeps of one adaptive step (bounded work); beyond: a global rebuild, as before
ADAPT_SAFETY = 0.5     # an adaptive substep goes this fraction of the way to the first triangle inversion


@njit(inline="always", error_model="numpy")
def _velocities(n, table, mu, use_motility, state, geom, vel):
    """The cells' velocities ``mu F + v0 n`` (the displacement over unit time) at the current forces.

    :param n: the cells in use.
    :param table: the parameter table.
    :param mu: the mobility.
    :param use_motility: whether some type is motile.
    :param state: the StateRecord.
    :param geom: the GeometryRecord (forces current).
    :param vel: the (n, 2) buffer written.
    :returns: the largest speed."""
    pol, ctype, force = state.pol, state.ctype, geom.force
    vmax = 0.0
    for v in range(n):
        ux, uy = displacement(v, force, pol, ctype, table, 1.0, mu, use_motility)
        vel[v, 0] = ux
        vel[v, 1] = uy
        sp = math.sqrt(ux * ux + uy * uy)
        if not sp <= vmax:
            vmax = sp
    return vmax


@njit(inline="always", error_model="numpy")
def _substep_length(n, cfg, state, vel, vmax, rem):
    """The next adaptive substep's length: ``ADAPT_SAFETY`` of the way to the first inversion, its largest
    move at most half the displacement bound, at most what is left of the step.

    :param n: the cells in use.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param vel: the velocities.
    :param vmax: their largest speed.
    :param rem: what is left of the step.
    :returns: ``(tau, last)``: the length, and whether it ends the step."""
    tau = ADAPT_SAFETY * inversion_time(state.pos, state.tri, state.off, 2 * n, cfg.Lx, cfg.Ly, vel)
    if vmax * tau > 0.5 * cfg.max_disp:
        tau = 0.5 * cfg.max_disp / vmax
    last = False
    if not tau < rem:
        tau = rem
        last = True
    return tau, last


@njit(inline="always", error_model="numpy")
def _adaptive_substep(n, table, cfg, state, geom, work, par, start, tau, last, nsub, max_sub):
    """One adaptive substep: the move by ``tau`` at the current forces and its flip repair; a substep that
    still inverts is undone and halved (then it no longer ends the step) until one repairs.

    :param n: the cells in use.
    :param table: the parameter table.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param start: an (n, 2) buffer (the substep's start).
    :param tau: the substep's length.
    :param last: whether it ends the step.
    :param nsub: the substeps taken so far.
    :param max_sub: the most allowed.
    :returns: ``(status, tau, last, nsub)``: OK with the substep taken; NEED_REBUILD with reason
        R_STILL_INVERTING past ``max_sub`` substeps (or a length of zero); or a failed flip repair's status."""
    pos, counts = state.pos, work.counts
    copy_rows(start, pos, n)
    while True:
        nsub += 1
        if nsub > max_sub or not tau > 0.0:
            counts[C_REASON] = R_STILL_INVERTING
            return NEED_REBUILD, tau, last, nsub
        bad = _move(state, geom, n, table, tau, cfg.mu, cfg.use_motility, cfg.max_disp, par)
        if bad < 0:
            st = ensure_delaunay(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par)
            if st == OK:
                return OK, tau, last, nsub
            if counts[C_REASON] != R_INVERTED:  # a flip failed: the caller rebuilds from these positions
                return st, tau, last, nsub
        copy_rows(pos, start, n)
        tau *= 0.5
        last = False


@njit(error_model="numpy", nogil=True)
def adaptive_step(n, table, cfg, state, geom, work, par, max_sub):
    """One step of length dt as substeps that the kept triangulation can follow.

    Starts from a valid Delaunay triangulation with fresh circumcentres.  Each substep takes the forces at
    its start (:func:`_velocities`), moves ``ADAPT_SAFETY`` of the way to the first triangle inversion
    (:func:`_substep_length`), at most half the displacement bound, then repairs Delaunay by flips; a
    substep that still inverts (round-off) is halved and redone (:func:`_adaptive_substep`).  Polarity is
    held.  counts[C_ADAPTIVE_SUBSTEPS] accumulates substeps.

    :param n: the cells in use.
    :param table: the parameter table.
    :param cfg: the :data:`.dynamics.StepSettings` (its ``dt`` is the step's length).
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param max_sub: the most substeps.
    :returns: OK, or NEED_REBUILD (counts[C_REASON] = R_STILL_INVERTING: more than ``max_sub`` substeps; or
        the flip repair's reason) with a valid state at the last good substep."""
    dt = cfg.dt
    vel = np.empty((n, 2))
    start = np.empty((n, 2))
    t_done = 0.0
    nsub = 0
    while t_done < dt:
        _forces(state, geom, n, table, cfg.use_perim, par)
        vmax = _velocities(n, table, cfg.mu, cfg.use_motility, state, geom, vel)
        tau, last = _substep_length(n, cfg, state, vel, vmax, dt - t_done)
        st, tau, last, nsub = _adaptive_substep(n, table, cfg, state, geom, work, par, start, tau, last, nsub,
                                                max_sub)
        if st != OK:
            work.counts[C_ADAPTIVE_SUBSTEPS] += nsub
            return st
        t_done = dt if last else t_done + tau
    work.counts[C_ADAPTIVE_SUBSTEPS] += nsub
    return OK


@njit(error_model="numpy", nogil=True)
def _back_to(src, state, kept, n):
    """The start of a retry: positions from ``src``, the triangulation from ``kept``.

    :param src: the positions to go back to.
    :param state: the StateRecord written.
    :param kept: copies of the rows in use of tri, off, adj, cc.
    :param n: the cells in use."""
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
    """Whether the repair stopped on the step's flip budget (the driver raises; nothing else is tried).

    :param st: a repair's status.
    :param counts: the counters (its reason in counts[C_REASON])."""
    return st == NEED_REBUILD and counts[C_REASON] == R_FLIP_BUDGET


@njit(inline="always", error_model="numpy")
def _track_euler_move(n, cfg, state, geom, work, par, kept, vel):
    """The first rescue of an Euler move within its bound that inverted a triangle: the same move, its repair
    tracked along it (:func:`tracked_repair`; before, such a step was redone as substeps, each repaired: an
    edge at its flip point then flipped back and forth at every substep).

    :param n: the cells in use.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord (``pos_prev``, ``pos_euler``: the move's ends).
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param kept: the kept triangulation (:func:`_back_to`).
    :param vel: an (n, 2) buffer.
    :returns: ``(status, refine, stop)``: ``refine`` when the step is to be redone as substeps; ``stop``
        when the step ends here on the flip budget.  A flip that failed leaves the Euler positions and the
        kept triangulation, for a global rebuild."""
    counts = work.counts
    st = tracked_repair(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par, geom.pos_prev, geom.pos_euler,
                        vel)
    if st == OK:
        counts[C_TRACKED] += 1
        return st, False, False
    if _over_budget(st, counts):
        return st, False, True
    if counts[C_REASON] != R_INVERTED:  # a flip failed: rebuild at the Euler positions
        _back_to(geom.pos_euler, state, kept, n)
        return st, False, False
    return st, True, False


@njit(inline="always", error_model="numpy")
def _refined_level(k, lim, table, n, cfg, state, geom, work, par, sub_prev, sub_end, vel, bad):
    """One level of the refined step: ``k`` substeps of ``dt / k`` with the polarity held, each repaired by
    flips (tracked along the substep when it inverted a triangle).

    :param k: the substeps.
    :param lim: the displacement bound of one substep.
    :param table: the parameter table.
    :param n: the cells in use.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param sub_prev: an (n, 2) buffer.
    :param sub_end: another.
    :param vel: another.
    :param bad: the last cell that broke the bound (-1 if none).
    :returns: ``(status, bad, partial, stop)``: ``partial`` when a substep still inverts at the finest level
        (the mechanics then advanced by part of dt), ``stop`` when the step ends on the flip budget."""
    pos, counts = state.pos, work.counts
    st = OK
    partial = False
    for _j in range(k):
        _forces(state, geom, n, table, cfg.use_perim, par)
        copy_rows(sub_prev, pos, n)
        bad = _move(state, geom, n, table, cfg.dt / k, cfg.mu, cfg.use_motility, lim, par)
        if bad >= 0:
            st = BLOWUP
            break
        st = ensure_delaunay(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par)
        if st != OK and counts[C_REASON] == R_INVERTED:  # a substep inverted: tracked, as the Euler move
            copy_rows(sub_end, pos, n)
            st = tracked_repair(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par, sub_prev, sub_end, vel)
        if st != OK:
            if _over_budget(st, counts):
                return st, bad, partial, True
            if k == (1 << MAX_REFINE) and counts[C_REASON] == R_INVERTED:
                # still inverting at the finest level: end the step here (mechanics advanced by (j+1)/k of dt)
                partial = True
            break
    return st, bad, partial, False


@njit(inline="always", error_model="numpy")
def _refine(st, bad, table, n, cfg, state, geom, work, par, kept, vel):
    """The step redone from the old positions as 2, 4, ..., 1024 substeps (:func:`_refined_level`), until a
    level succeeds or ends partial; counted in counts[C_REFINED].

    :param st: the status so far.
    :param bad: the cell that broke the bound (-1 if none).
    :param table: the parameter table.
    :param n: the cells in use.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param kept: the kept triangulation.
    :param vel: an (n, 2) buffer.
    :returns: ``(status, bad, partial, stop)`` of the last level tried (``stop``: the flip budget)."""
    counts = work.counts
    sub_prev = np.empty((n, 2))
    sub_end = np.empty((n, 2))
    partial = False
    k = 1
    for _ in range(MAX_REFINE):
        k *= 2
        _back_to(geom.pos_prev, state, kept, n)
        st = ensure_delaunay(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par)
        if st != OK:
            break
        # the finest level accepts any finite move below a quarter box (what an
        # unguarded Euler code does); coarser levels keep the one-spacing bound
        lim = cfg.max_disp if k < (1 << MAX_REFINE) else 0.25 * min(cfg.Lx, cfg.Ly)
        st, bad, partial, stop = _refined_level(k, lim, table, n, cfg, state, geom, work, par, sub_prev, sub_end,
                                                vel, bad)
        if stop:
            return st, bad, partial, True
        if st == OK or partial:
            counts[C_REFINED] += 1
            break
    return st, bad, partial, False


@njit(inline="always", error_model="numpy")
def _settle(st, partial, bad, first_bad, table, n, cfg, state, geom, work, par, kept):
    """What a refined step that did not succeed becomes: with ``adaptive``, a step still inverting at 1024
    uniform substeps is redone as :func:`adaptive_step` (only here, so every step that succeeded before is
    unchanged); else a partial step asks for a global rebuild (R_STILL_INVERTING), a move past the bound
    is a blow-up, and an inversion falls back to the plain Euler step and a global rebuild.

    :param st: the refined step's status.
    :param partial: whether it ended partial.
    :param bad: the last cell that broke the bound.
    :param first_bad: the Euler move's (-1 if none).
    :param table: the parameter table.
    :param n: the cells in use.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param kept: the kept triangulation.
    :returns: ``(status, cell, stop)`` as :func:`rescue_step`."""
    counts = work.counts
    if _over_budget(st, counts):
        return st, -1, True
    if partial and cfg.adaptive:
        _back_to(geom.pos_prev, state, kept, n)
        st = ensure_delaunay(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par)
        if st == OK:
            st = adaptive_step(n, table, cfg, state, geom, work, par, MAX_ADAPTIVE)
        if st == OK:
            counts[C_ADAPTIVE_STEPS] += 1
        elif _over_budget(st, counts):
            return st, -1, True
    elif partial:
        counts[C_REASON] = R_STILL_INVERTING
        st = NEED_REBUILD
    elif st != OK:
        if first_bad >= 0 or st == BLOWUP:
            return BLOWUP, first_bad if first_bad >= 0 else bad, True
        _back_to(geom.pos_euler, state, kept, n)
        st = NEED_REBUILD
    return st, -1, False


@njit(inline="always", error_model="numpy")
def rescue_step(st, bad, table, n, cfg, state, geom, work, par):
    """Rescue a step whose Euler move broke the displacement bound (``bad >= 0``) or inverted a triangle
    (``bad < 0``; the Euler positions in ``geom.pos_euler``): :func:`_track_euler_move`, else
    :func:`_refine`, then :func:`_settle`.  The kept triangulation, valid at the old positions
    (``geom.pos_prev``), is copied first (a rare path: copies are fine).

    :param st: the Euler step's status.
    :param bad: the cell that broke the bound, or -1.
    :param table: the parameter table.
    :param n: the cells in use.
    :param cfg: the StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :returns: ``(status, cell, stop)``: with ``stop`` the step ends now (NEED_REBUILD with R_FLIP_BUDGET, or
        BLOWUP with the offending cell); else the status the step goes on with (OK or NEED_REBUILD)."""
    ntri = 2 * n
    kept = (state.tri[:ntri].copy(), state.off[:ntri].copy(), state.adj[:ntri].copy(), state.cc[:n].copy())
    vel = np.empty((n, 2))
    first_bad = bad
    if bad < 0:
        st, refine, stop = _track_euler_move(n, cfg, state, geom, work, par, kept, vel)
        if stop or not refine:
            return st, -1, stop
    st, bad, partial, stop = _refine(st, bad, table, n, cfg, state, geom, work, par, kept, vel)
    if stop:
        return st, -1, True
    return _settle(st, partial, bad, first_bad, table, n, cfg, state, geom, work, par, kept)
