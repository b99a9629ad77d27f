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

One step (:func:`_mech_step`): dual edges, areas, perimeters and forces on the
(valid) kept triangulation; Euler move; Delaunay repair at the new positions
(pre-test, exact test and Lawson flips); polarity noise (those passes:
:mod:`.euler`).  A move that inverts a triangle is kept and its repair tracked
along it (:func:`.tracking.tracked_repair`, counted in ``counts[C_TRACKED]``).
A move that breaks the displacement bound (a near-coincident pair
overshooting), or whose tracked repair fails, is redone from the old positions
as 2, 4, ..., 1024 substeps (each repaired the same way) with the polarity
held, counted in ``counts[C_REFINED]``; if that fails, an inversion falls back
to the plain Euler step and a global rebuild, a displacement still above the
bound is reported as BLOWUP.  With ``adaptive``, a step still inverting at 1024
substeps is redone by :func:`.rescue.adaptive_step` (counted in
counts[C_ADAPTIVE_STEPS], its substeps in counts[C_ADAPTIVE_SUBSTEPS]) before
falling back to a global rebuild (those rescues: :mod:`.rescue`).
counts[C_FLIPS] accumulates flips; the flips of one step (all its repairs,
counts[C_STEP_FLIPS]) above ``max_flips`` end the call with NEED_REBUILD and
reason R_FLIP_BUDGET, which the driver raises as an error.  With growth, each
step then samples births and deaths from the rates at the step's start
geometry (growth.py), applies them with local insertions and removals, and
repairs the triangulation (:func:`_growth_step`).

The named steps that split a kernel (:func:`_call_settings`,
:func:`_noise_scales`, :func:`_wrap_step`, and those of :mod:`.rescue`) are
``inline="always"``: numba inlines them into the caller's IR, so the compiled
code is what the one long function compiled to.  None of them tests ``par`` or
``growth``.
"""
import math
from collections import namedtuple

import numpy as np

from ._jit import njit
from .codes import (  # noqa: F401  (re-exported: the kernels' status and counter names, as before)
    BLOWUP,
    C_ADAPTIVE_STEPS,
    C_ADAPTIVE_SUBSTEPS,
    C_REASON,
    C_REFINED,
    C_STEP_FLIPS,
    C_TOUCHED,
    C_TRACKED,
    EVENT_REASON,
    NEED_GROW,
    NEED_REBUILD,
    OK,
    R_FLIP_BUDGET,
    R_INVERTED,
    R_PRETEST_OVERFLOW,
    R_STILL_INVERTING,
    TOO_FEW,
    TOO_MANY,
    TOO_MANY_EVENTS,
)
from .euler import _forces, _move, noise
from .growth import apply_events, rates, sample_bernoulli, sample_exact
from .mechanics import _circ
from .parallel import noise_par
from .params import COL
from .repair import ensure_delaunay
from .rescue import (  # noqa: F401  (re-exported: their old home)
    ADAPT_SAFETY,
    MAX_ADAPTIVE,
    MAX_REFINE,
    _back_to,
    _over_budget,
    adaptive_step,
    rescue_step,
)
from .tracking import MAX_TRACK, TRACK_SAFETY, copy_rows, inversion_time, tracked_repair  # noqa: F401
from .triangulation import wrap

_DR = COL["Dr"]
WRAP_EVERY = 256
FLIP_BUDGET_PER_CELL = 10   # default flip budget of one step: this many flips per cell ...
FLIP_BUDGET_BASE = 1000     # ... plus this many (Tissue.step's max_flips sets another)


@njit(error_model="numpy", nogil=True)
def _mech_step(key, gstep, sq, table, n, cfg, state, geom, work, par):
    """One step of the mechanics (everything in a step but growth and the periodic wrap): forces, Euler move,
    Delaunay repair, the rescues of :func:`.rescue.rescue_step` when the move broke its bound or inverted a
    triangle, polarity noise (step ``gstep``).  See the module docstring.

    :param key: the noise stream's key.
    :param gstep: the step's counter in it.
    :param sq: ``sqrt(2 Dr dt)`` per type.
    :param table: the parameter table.
    :param n: the cells in use.
    :param cfg: the call's StepSettings (``max_disp`` a length, ``max_flips`` the budget: :func:`_call_settings`).
    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :returns: ``(status, cell)``: OK or NEED_REBUILD after the noise; NEED_REBUILD with R_FLIP_BUDGET, or BLOWUP
        with the offending cell, before it (the caller reports the step as not done)."""
    pos, counts = state.pos, work.counts
    copy_rows(geom.pos_prev, pos, n)
    _forces(state, geom, n, table, cfg.use_perim, par)
    bad = _move(state, geom, n, table, cfg.dt, cfg.mu, cfg.use_motility, cfg.max_disp, par)
    if bad >= 0:
        rescue = True
        st = BLOWUP
    else:
        st = ensure_delaunay(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par)
        if _over_budget(st, counts):
            return st, -1
        rescue = st != OK and counts[C_REASON] == R_INVERTED
        if rescue:
            copy_rows(geom.pos_euler, pos, n)
    if rescue:
        st, cell, stop = rescue_step(st, bad, table, n, cfg, state, geom, work, par)
        if stop:
            return st, cell
    if cfg.use_noise:
        if par is None:
            noise(n, state.pol, state.ctype, sq, key, gstep)
        else:
            noise_par(n, state.pol, state.ctype, sq, key, gstep)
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
    and removals, then the triangulation's repair.

    :param key: the noise stream's key.
    :param gstep: the step's counter in it.
    :param table: the parameter table.
    :param n: the cells in use.
    :param cfg: the call's StepSettings.
    :param state: the StateRecord.
    :param geom: the GeometryRecord (the geometry at the step's start).
    :param work: the ScratchRecord.
    :param par: None or the threaded buffers.
    :param growth: the tuple :data:`GROWTH_FIELDS`.
    :returns: ``(status, cell, n)``: OK to go on, else the status :func:`run_steps` reports (``cell``: the
        number of events for TOO_MANY_EVENTS)."""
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


@njit(inline="always", error_model="numpy")
def _call_settings(cfg, n):
    """The call's bounds from its starting cell number: a move of ``cfg.max_disp`` mean spacings (as a length),
    and the flip budget of one step (all its repairs): ``cfg.max_flips`` if set, else
    ``FLIP_BUDGET_PER_CELL n + FLIP_BUDGET_BASE``.

    :param cfg: the StepSettings the driver built (``max_disp`` in mean spacings, ``max_flips`` 0 for the default).
    :param n: the cells at the call's start.
    :returns: the StepSettings the steps run with."""
    dt, Lx, Ly = cfg.dt, cfg.Lx, cfg.Ly
    max_flips = cfg.max_flips if cfg.max_flips > 0 else FLIP_BUDGET_PER_CELL * n + FLIP_BUDGET_BASE
    return StepSettings(dt, cfg.mu, Lx, Ly, cfg.max_disp * math.sqrt(Lx * Ly / n), max_flips, cfg.use_perim,
                        cfg.use_motility, cfg.use_noise, cfg.adaptive)


@njit(inline="always", error_model="numpy")
def _noise_scales(table, dt):
    """The polarity noise's amplitude per cell type.

    :param table: the parameter table.
    :param dt: the step.
    :returns: ``sqrt(2 Dr dt)`` per type."""
    sq = np.empty(table.shape[0])
    for ty in range(table.shape[0]):
        sq[ty] = math.sqrt(2.0 * table[ty, _DR] * dt)
    return sq


@njit(inline="always", error_model="numpy")
def _wrap_step(state, geom, n, Lx, Ly):
    """The periodic upkeep of every ``WRAP_EVERY``-th step: positions wrapped into the box (the triangles'
    image offsets follow), unit polarities renormalised against round-off drift, circumcentres recomputed.

    :param state: the StateRecord.
    :param geom: the GeometryRecord.
    :param n: the cells in use.
    :param Lx: the box's width.
    :param Ly: its height."""
    pos, pol, tri, off, dvec = state.pos, state.pol, state.tri, state.off, geom.dvec
    ntri = 2 * n
    wrap(pos, tri, off, n, ntri, Lx, Ly, geom.shift)
    for v in range(n):  # keep |pol| = 1 against round-off drift
        r = 1.0 / math.sqrt(pol[v, 0] ** 2 + pol[v, 1] ** 2)
        pol[v, 0] *= r
        pol[v, 1] *= r
    for t in range(ntri):
        _circ(pos, tri, off, t, Lx, Ly, dvec)


@njit(error_model="numpy", nogil=True)  # nogil: tissues can step in parallel threads
def run_steps(n_steps, key, step0, n, table, cfg, state, geom, work, par, growth):
    """Advance up to ``n_steps`` steps (each: the module docstring).  A call that completes all ``n_steps``
    ends with the geometry arrays current (the serial kernels of ``mechanics.compute_all``, whatever ``par``),
    which the driver marks valid.  With ``growth``, the arrays need room for ``n + n // 8 + 16`` cells at every
    step start (else NEED_GROW is returned before the step).  Each (par, growth) combination of None / tuple
    is compiled on its own (module docstring).

    :param n_steps: the most steps to run.
    :param key: the noise stream's key.
    :param step0: its counter at the first step.
    :param n: the cells in use.
    :param table: the parameter table (params.COL).
    :param cfg: the call's :data:`StepSettings`: the step ``dt``, mobility ``mu``, box ``Lx``/``Ly``,
        ``max_disp`` (bound on a step's move in mean spacings at the call's starting ``n``), ``max_flips`` (the
        flip budget of one step, 0 for ``FLIP_BUDGET_PER_CELL n + FLIP_BUDGET_BASE``), ``use_*`` (off: the terms
        no type has) and ``adaptive``.
    :param state: the StateRecord (state.py), read by field name.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param par: None (one thread) or the threaded passes' buffers ``(flags, abuf, pbuf, fbuf)``.
    :param growth: None, or the tuple :data:`GROWTH_FIELDS` (``mut``: one row per cell type, target type or
        -1 and probability, mutates the new daughter of a division).
    :returns: ``(steps_done, status, cell, n)``."""
    cfg = _call_settings(cfg, n)
    sq = _noise_scales(table, cfg.dt)
    cap_cells = state.pos.shape[0]
    st = ensure_delaunay(state, geom, work, n, cfg.Lx, cfg.Ly, cfg.max_flips, par)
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
            _wrap_step(state, geom, n, cfg.Lx, cfg.Ly)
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
