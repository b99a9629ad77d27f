"""The step driver: runs the compiled step loop in chunks and turns what it
returns into the tissue's next state or an error, through one table.

:func:`advance` is ``Tissue.step``'s engine (the step-size guard, in
:mod:`.guard`, has already chosen ``dt``).  The compiled loop
(``dynamics.run_steps``) returns ``(steps done, status, cell, n)``; every
status has one entry in :data:`ON_STATUS`:

* ``"go"``: carry on (OK; NEED_GROW after the arrays have grown);
* ``"rebuild"``: rebuild the triangulation globally and carry on, unless the
  rebuilds come as a storm or right after one another (then the call is
  undone and ``SimulationError(kind="rebuild")`` raised), or the repair
  stopped on the step's flip budget (the call is undone and
  ``SimulationError(kind="flips")`` raised);
* ``"keep"``: a growth limit: ``SimulationError`` with the tissue kept as it
  is after the last completed step;
* ``"undo"``: a blow-up: the call is undone, ``SimulationError(kind="blowup")``
  names the cell, the step and the bound.

Ctrl-C between two chunks undoes the call too.  Chunking (CHUNK_CELL_STEPS,
CHUNK_SECONDS) is bitwise neutral: each chunk starts with the same Delaunay
repair a step starts with.
"""
from __future__ import annotations

import time

import numba
import numpy as np

from . import codes, state
from .codes import BLOWUP, NEED_GROW, NEED_REBUILD, OK, TOO_FEW, TOO_MANY, TOO_MANY_EVENTS
from .dynamics import FLIP_BUDGET_BASE, FLIP_BUDGET_PER_CELL, StepSettings, run_steps
from .errors import SimulationError
from .growth import LAWS, SAMPLERS

MAX_DISP = 1.0          # largest displacement of one cell in one step, in cell spacings
REBUILD_STORM = 50      # more global rebuilds than this in one call, and more than 1 per 2 steps: stop
CHUNK_CELL_STEPS = 100_000  # one compiled call runs at most this many cell-(sub)steps (~20 ms at 0.2 us per
                            # cell-step, ~0.6 s with fast turnover), so Ctrl-C interrupts a long step() within ~1 s;
                            # splitting a run into calls is bitwise neutral (repair.ensure_delaunay)
CHUNK_SECONDS = 0.3     # ... and at most this long at the tissue's last measured cost per step (down to 1 step)
FIRST_CHUNK = 16        # steps of a tissue's first chunk, before its cost per step is known

ON_STATUS = {OK: "go", NEED_GROW: "go", NEED_REBUILD: "rebuild", TOO_MANY: "keep", TOO_FEW: "keep",
             TOO_MANY_EVENTS: "keep", BLOWUP: "undo"}
KIND = {TOO_MANY: "too_many", TOO_FEW: "too_few", TOO_MANY_EVENTS: "events"}


def _limit(st, t, cell, g, min_cells):
    """What a growth limit (an ON_STATUS "keep" status) hit, in words."""
    if st == TOO_MANY:
        return f"the tissue grew to {t._n} cells, above max_cells = {g.max_cells}"
    if st == TOO_FEW:
        return f"a death would take the tissue ({t._n} cells) below the minimum {min_cells}"
    return f"{cell} birth/death events in one step: rate * dt is far from small"


def growth_args(t, g, min_cells):
    """run_steps' ``growth`` (dynamics.GROWTH_FIELDS), or None without growth (its kernels are then not compiled)."""
    if g is None:
        return None
    state.lazy(t, "growth")
    return (LAWS[g.law], g.P_h, SAMPLERS[g.sampler], g.division_distance, min_cells, g.max_cells, t._rb,
            t._rd, t._vrb, t._vrd, t._ev_kind, t._ev_cell, t._dead, g.mutation_table(len(t._types)))


def parallel_args(t, par):
    """run_steps' ``par``: None (one thread; the threaded kernels are then not compiled) or the buffers."""
    if not par:
        return None
    state.lazy(t, "parallel")
    return (t._flags, t._abuf, t._pbuf, t._fbuf)


def _count(t):
    """Add the kernels' counters of the last chunk to the tissue's stats."""
    c = t._counts
    st = t._stats
    for slot, key in codes.COUNTED.items():
        if slot in (codes.C_ADAPTIVE_STEPS, codes.C_ADAPTIVE_SUBSTEPS) and not c[codes.C_ADAPTIVE_STEPS]:
            continue   # these keys appear in stats only once a step has been rescued
        st[key] = st.get(key, 0) + int(c[slot])


PAR_MIN_CELLS = 4096    # below this, threads="auto" runs single-threaded (python -m studies.speed.bench_sim)


def thread_count(t):
    """The threads a step call of ``t`` uses: its ``threads`` setting; "auto": all of numba's threads from
    PAR_MIN_CELLS cells up, else one (never chosen from the machine's load)."""
    k = t.threads
    if k != "auto":
        return k
    mx = numba.config.NUMBA_NUM_THREADS
    return 1 if t._n < PAR_MIN_CELLS or mx < 2 else mx


def step_settings(t, dt):
    """run_steps' :data:`~.dynamics.StepSettings` for steps of ``dt`` (``max_disp`` in mean spacings: run_steps
    converts it at the call's cell number), kept on the tissue until what they depend on changes."""
    key = (dt, t._adaptive, t._uses, t._flip_budget)
    if t._step_key != key:
        use_perim, use_motility, use_noise = t._uses
        budget = 0 if t._flip_budget is None else int(t._flip_budget)   # 0: run_steps' default for its n
        t._step_cfg = StepSettings(float(dt), float(t._mu), float(t._Lx), float(t._Ly), float(MAX_DISP), budget,
                                   use_perim, use_motility, use_noise, t._adaptive)
        t._step_key = key
    return t._step_cfg


def flip_budget(t, n):
    """The flip budget of one step of ``t`` at ``n`` cells (Tissue.flip_budget; run_steps' default)."""
    return t._flip_budget if t._flip_budget is not None else FLIP_BUDGET_PER_CELL * n + FLIP_BUDGET_BASE


def _run_chunk(t, total, done, dt, bufs, ev):
    """One compiled call of the step loop, and its bookkeeping (cell number, counters, step counter, the cost
    per step).  It returns to Python often (Ctrl-C): at most CHUNK_CELL_STEPS cell-steps, or CHUNK_SECONDS at
    the step cost last measured (rescued steps cost up to ~20,000 substeps each); any split is bitwise
    neutral.

    :param t: the tissue.
    :param total: the steps of this call.
    :param done: the steps done so far.
    :param dt: the step.
    :param bufs: run_steps' ``par`` (:func:`parallel_args`).
    :param ev: run_steps' ``growth`` (:func:`growth_args`).
    :returns: ``(s, st, cell, n)``: the steps done, the status, its cell, and the cell number the chunk
        started at."""
    n = t._n
    cfg = step_settings(t, dt)
    t._counts[:] = 0
    est = t._sec_per_step
    cap = FIRST_CHUNK if est is None else max(1, int(CHUNK_SECONDS / max(est, 1e-9)))
    chunk = min(total - done, max(1, CHUNK_CELL_STEPS // n), cap)
    t_chunk = time.perf_counter()
    rec, geo, work = t._records
    s, st, cell, n_new = run_steps(chunk, np.uint64(t._key), t._step, n, t._table, cfg, rec, geo, work, bufs, ev)
    t_chunk = time.perf_counter() - t_chunk
    t._kernel_s += t_chunk
    if s > 0:
        t._sec_per_step = t_chunk / s
    t._n = n_new
    _count(t)
    t._step += s
    t._stats["steps"] += s
    return s, st, cell, n


def _raise_limit(t, st, cell, done, g, min_cells):
    """A growth limit (an ON_STATUS "keep" status): the tissue is kept as it is after the last completed step.

    :param t: the tissue.
    :param st: the status.
    :param cell: its cell (the event count for TOO_MANY_EVENTS).
    :param done: the steps done in this call.
    :param g: the tissue's Growth.
    :param min_cells: the fewest cells allowed.
    :raises SimulationError: always."""
    t._moved()
    what = _limit(st, t, cell, g, min_cells)
    raise SimulationError(f"step {done} of this call: {what}; the tissue is kept as it is after that "
                          f"step (save it with .save())", step=done, bound=what, kind=KIND[st])


def _raise_flip_budget(t, snap, done, n):
    """A step's repair passed the flip budget: the call is undone.

    :param t: the tissue.
    :param snap: its snapshot from before the call.
    :param done: the steps done in this call.
    :param n: the cell number the chunk started at (the budget's).
    :raises SimulationError: always (kind "flips")."""
    c = t._counts
    count, a, b = int(c[codes.C_STEP_FLIPS]), int(c[codes.C_FLIP_CELL]), int(c[codes.C_FLIP_CELL2])
    bound = flip_budget(t, n)
    at = t._step - 1
    t._restore(snap)
    raise SimulationError(
        f"step {done} of this call (tissue step {at}): the Delaunay repair flipped more than {bound:,} "
        f"edges in one step (flip budget; stopped at {count:,}, last flip: the edge between cells "
        f"{a} and {b}): the repair is cycling or the geometry is degenerate; the tissue is as it was "
        f"before this call (Tissue.flip_budget sets the bound)", step=done, cell=a,
        bound=f"<= {bound} flips per step", kind="flips")


def _raise_blowup(t, snap, done, cell):
    """A cell moved past the displacement bound: the call is undone.

    :param t: the tissue.
    :param snap: its snapshot from before the call.
    :param done: the steps done in this call.
    :param cell: the cell.
    :raises SimulationError: always (kind "blowup")."""
    pos = t._pos[cell].copy()
    t._restore(snap)
    raise SimulationError(
        f"step {done} of this call: cell {cell} at {pos.tolist()} moved more than "
        f"{MAX_DISP:g} mean spacings in one step (or to a non-finite position); "
        f"lower dt (stability bound {t.max_stable_dt():.4g}) or the activity v0",
        step=done, cell=int(cell), bound=f"|dr| <= {MAX_DISP:g} * spacing per step", kind="blowup")


class _Rebuilds:
    """The global rebuilds of one call, and the checks that stop it: a rebuild right after another with no
    step between, or a storm (more than REBUILD_STORM mechanical rebuilds, and more than 1 per 2 steps)."""

    def __init__(self):
        """No rebuild yet."""
        self.count = 0
        self.mech = 0          # those not caused by a division or death's local update
        self.last = -1         # the call's step count at the last one

    def rebuild(self, t, snap, s, done):
        """Rebuild ``t``'s triangulation globally, or undo the call and raise.

        :param t: the tissue.
        :param snap: its snapshot from before the call.
        :param s: the steps the last chunk did.
        :param done: the steps done in this call.
        :raises SimulationError: kind "rebuild" (the call undone)."""
        if s == 0 and self.count and self.last == done:
            t._restore(snap)
            raise SimulationError(f"step {done} of this call: the triangulation is invalid right after a "
                                  f"global rebuild", step=done, bound="valid Delaunay after rebuild",
                                  kind="rebuild")
        self.count += 1
        self.last = done
        code = int(t._counts[codes.C_REASON])
        reason = codes.reason_text(code)
        if not codes.is_event_reason(code):  # a division/death's local update is not the geometry's fault
            self.mech += 1
        if self.mech > REBUILD_STORM and self.mech * 2 > done:
            t._restore(snap)
            raise SimulationError(
                f"step {done} of this call: rebuild storm, {self.mech} global rebuilds in {done} steps "
                f"(last: '{reason}'): the geometry is degenerate (cells near slivers or near-coincident: "
                f"e.g. p0 >= 5, or births and deaths far faster than mechanical relaxation), so local "
                f"updates cannot keep up; the tissue is as it was before this call", step=done,
                bound=f"<= {REBUILD_STORM} rebuilds, or 1 per 2 steps", kind="rebuild")
        try:
            t._rebuild(reason)
        except (ValueError, SimulationError) as exc:
            t._restore(snap)
            raise SimulationError(f"step {done} of this call: global rebuild after '{reason}' failed: {exc}",
                                  step=done, bound="valid periodic triangulation", kind="rebuild") from None


def advance(t, total, dt, min_cells):
    """Run ``total`` steps of ``dt`` on tissue ``t`` (see the module docstring): compiled chunks
    (:func:`_run_chunk`), each status handled through :data:`ON_STATUS`.

    :param t: the tissue.
    :param total: the steps.
    :param dt: the step.
    :param min_cells: the fewest cells a death may leave.
    :raises SimulationError: a growth limit (the tissue kept after the last step), or a blow-up, a passed
        flip budget or a failed rebuild (the call undone).
    :raises KeyboardInterrupt: Ctrl-C between two chunks (the call undone)."""
    nth = t._thread_count()
    par = nth > 1
    bufs = parallel_args(t, par)
    if par:
        numba.set_num_threads(nth)
    snap = t._snapshot()
    done = 0
    rebuilds = _Rebuilds()
    t._moved()
    g = t.growth
    ev = growth_args(t, g, min_cells)
    fresh = False
    try:
        while done < total:
            if g is not None and t._n + t._n // 8 + 16 > t._cap:
                state.alloc(t, int(t._cap * 1.5) + 64)
                bufs = parallel_args(t, par)
                ev = growth_args(t, g, min_cells)
            s, st, cell, n = _run_chunk(t, total, done, dt, bufs, ev)
            done += s
            action = ON_STATUS.get(st)
            fresh = st == OK   # the whole chunk ran, and run_steps left the geometry current (its docstring)
            if action == "go":
                continue
            if action == "keep":
                _raise_limit(t, st, cell, done, g, min_cells)
            if action == "rebuild" and codes.is_flip_budget(int(t._counts[codes.C_REASON])):
                _raise_flip_budget(t, snap, done, n)
            if action == "rebuild":
                rebuilds.rebuild(t, snap, s, done)
                continue
            if action == "undo":
                _raise_blowup(t, snap, done, cell)
            t._restore(snap)
            raise RuntimeError(f"run_steps returned status {st} ({codes.STATUS.get(st, 'unknown')}), which "
                               f"driver.ON_STATUS does not handle")
    except KeyboardInterrupt:  # Ctrl-C between two compiled chunks: undo the call, as for an error
        t._restore(snap)
        raise
    t._moved()
    if total > 0 and fresh:
        t._current()
