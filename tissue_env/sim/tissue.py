"""The :class:`Tissue`: state of an SPV tissue on a periodic box."""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from types import MappingProxyType

import numba
import numpy as np
from numpy.typing import ArrayLike

from tissue_env._checks import invalid

from . import construct, edits, guard, observe, savefile
from . import mechanics as mech
from .construct import MIN_CELLS
from .growth import Growth
from .guard import GUARD_EVERY, MAX_SUBSTEPS, RATE_DT_MAX, GuardWarning, RateWarning, WorkBudgetError  # noqa: F401
from .params import CellType, pack_types
from .rng import key_from_seed
from .starts import TissueStarts
from .upkeep import TissueUpkeep


class Tissue(TissueStarts, TissueUpkeep):
    """A confluent tissue of Voronoi cells in a periodic rectangular box.

    Construct with :meth:`random`, :meth:`from_positions` or
    :meth:`hexagonal`.  Observables are computed on demand from the current
    positions; :meth:`step` advances the overdamped active dynamics.  All
    array attributes return fresh copies.

    Units: lengths in units of the initial mean cell spacing (so a box of side
    ``sqrt(n)`` has mean cell area 1), time in units of ``1 / (mu K_r)``.

    :param positions: (n, 2) cell positions (wrapped into the box).
    :param box: the box's side, or (Lx, Ly).
    :param cell_types: (n,) type index per cell.
    :param types: the CellType of each index.
    :param seed: the noise stream's seed.
    :param angles: (n,) polarity angles (default: drawn from ``seed``).
    :param mu: mobility.
    """

    # ------------------------------------------------------------------ build
    def __init__(self, positions, box, cell_types, types, seed=0, angles=None, mu=1.0):
        Lx, Ly, types, table, xy, ct, ang, mu = construct.checked_start(positions, box, cell_types, types, seed,
                                                                        angles, mu)
        n = len(xy)
        self._Lx, self._Ly = Lx, Ly
        self._types = types
        self._set_table(table)
        self._mu = mu
        self._key = key_from_seed(seed)
        self._step = 0
        self._n = n
        self._alloc(n)
        self._pos[:n] = xy
        self._pol[:n, 0] = np.cos(ang)
        self._pol[:n, 1] = np.sin(ang)
        self._ctype[:n] = ct
        self._stats = {"flips": 0, "rebuilds": 0, "steps": 0, "refined_steps": 0, "births": 0, "deaths": 0,
                       "mutations": 0, "rebuild_reasons": []}
        self._runtime()
        self._rebuild("initial")
        self._stats["rebuilds"] = 0
        self._stats["rebuild_reasons"] = []

    # ------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        return self._n

    @property
    def box(self) -> np.ndarray:
        """Box sides ``array([Lx, Ly])``."""
        return np.array([self._Lx, self._Ly])

    @property
    def mu(self) -> float:
        return self._mu

    @property
    def positions(self) -> np.ndarray:
        p = self._pos[: self._n].copy()
        p[:, 0] = np.mod(p[:, 0], self._Lx)
        p[:, 1] = np.mod(p[:, 1], self._Ly)
        p[p[:, 0] >= self._Lx, 0] = 0.0
        p[p[:, 1] >= self._Ly, 1] = 0.0
        return p

    @property
    def cell_types(self) -> np.ndarray:
        """Type index of every cell (a copy); assign an array of n indices to
        change types in place (e.g. to seed a mutant clone), validated first."""
        return self._ctype[: self._n].astype(np.int64)

    @cell_types.setter
    def cell_types(self, ct: ArrayLike) -> None:
        c = np.asarray(ct)
        if c.shape != (self._n,) or not np.issubdtype(c.dtype, np.integer):
            raise ValueError(f"cell_types: shape {c.shape}, dtype {c.dtype}; allowed: ({self._n},) integers")
        if c.min() < 0 or c.max() >= len(self._types):
            raise ValueError(f"cell_types hold {int(c.min())}..{int(c.max())}; allowed: 0..{len(self._types) - 1}")
        self._ctype[: self._n] = c
        self._moved()

    @property
    def angles(self) -> np.ndarray:
        """Polarity angles theta in (-pi, pi] (the state holds n = (cos, sin))."""
        return np.arctan2(self._pol[: self._n, 1], self._pol[: self._n, 0])

    @property
    def polarities(self) -> np.ndarray:
        """Unit polarity vectors n_i, shape (n, 2)."""
        return self._pol[: self._n].copy()

    @property
    def types(self) -> tuple[CellType, ...]:
        """The cell types (a tuple of :class:`CellType`); assign a tuple of the
        same length to change their parameters (e.g. a therapy): validated
        before anything changes, takes effect from the next step."""
        return self._types

    @types.setter
    def types(self, types: Sequence[CellType]) -> None:
        types = tuple(types)
        if len(types) != len(self._types):
            raise ValueError(f"types: {len(types)} given; allowed: exactly {len(self._types)} (one per type index)")
        table = pack_types(types)
        self._types = types
        self._set_table(table)
        self._retabled()

    @property
    def time_steps(self) -> int:
        """Number of integration steps taken so far (the RNG counter)."""
        return self._step

    @property
    def stats(self) -> dict:
        """Counters: flips, rebuilds (global fallbacks after construction, with
        their steps and reasons), steps, tracked_steps (steps whose Euler move
        inverted a triangle of the kept triangulation, repaired along the move:
        the same move), refined_steps (steps redone as substeps because the
        Euler move broke the displacement bound, or its tracked repair failed),
        births, deaths, mutations (daughters that changed type at division)."""
        s = dict(self._stats)
        s["rebuild_reasons"] = list(s["rebuild_reasons"])
        return s

    def stats_view(self):
        """The counters of :attr:`stats` as a read-only live view (no copy of
        the rebuild log: for callers that read a few counters every step)."""
        return MappingProxyType(self._stats)

    @property
    def kernel_seconds(self) -> float:
        """Wall seconds this object has spent inside the compiled step loop
        (``run_steps``) since it was built: with a caller's own clock, the
        share of a step spent outside it (the benchmarks' overhead figure).
        Not part of the state (copies and loaded tissues start at 0)."""
        return self._kernel_s

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """(tri, off): corner cells and image offsets of the 2n Delaunay
        triangles; corner k of triangle t sits at
        ``positions[tri[t, k]] + off[t, k] * box``."""
        return observe.triangles(self)

    # ----------------------------------------------------------- observables
    def areas(self) -> np.ndarray:
        self._geometry()
        return self._area[: self._n].copy()

    def perimeters(self) -> np.ndarray:
        self._geometry()
        return self._perim[: self._n].copy()

    def energy(self) -> float:
        """``sum K/2 (a - a0)^2 + gamma/2 (p - p0)^2`` (paper's convention)."""
        self._geometry()
        return float(mech.energy(self._n, self._ctype, self._table, self._area, self._perim))

    def forces(self) -> np.ndarray:
        """``F_i = -dE/dr_i``, shape (n, 2)."""
        self._geometry()
        return self._force[: self._n].copy()

    def pressures(self) -> np.ndarray:
        """``P = -K (a - a0) - gamma p (p - p0) / (2 a)`` per cell."""
        return observe.pressures(self)

    def rates(self, growth: Growth | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Birth and death rates ``(rb, rd)`` per cell under ``growth`` (default:
        the tissue's own), from the current geometry.

        :param growth: the growth rules (default: the tissue's own).
        :returns: ``(rb, rd)``, one rate per cell.
        """
        return observe.rates(self, self.growth if growth is None else growth)

    def type_summary(self) -> np.ndarray:
        """Per cell type (rows): count, mean area, mean perimeter, mean shape
        index p / sqrt(a), mean pressure (means 0 for an absent type)."""
        self._geometry()
        out = np.empty((len(self._types), 5))
        mech.type_summary(self._n, self._ctype, self._table, self._area, self._perim, out)
        return out

    def shape_index(self) -> float:
        """Mean ``p / sqrt(a)`` over cells."""
        self._geometry()
        return float(np.mean(self._perim[: self._n] / np.sqrt(self._area[: self._n])))

    def neighbors(self) -> list[np.ndarray]:
        """List of arrays: the Voronoi neighbours of each cell, counter-clockwise (any number of them)."""
        return observe.neighbors(self)

    def polygons(self) -> list[np.ndarray]:
        """List of (m, 2) arrays: the Voronoi polygon of each cell,
        counter-clockwise, unwrapped around the cell centre in ``positions``."""
        return observe.polygons(self)

    # -------------------------------------------------------------- dynamics
    def stiffness(self) -> tuple[float, int]:
        """(lambda, type): the step-size guard's bulk stiffness and the cell
        type that sets it.

        ``lambda = GUARD_SCALE * max over types of the median over that type's
        cells of mechanics.local_stiffness``.  The median measures the bulk:
        isolated stiff pockets (a near-coincident pair in the fluid) exceed
        their local limit at the paper's dt without blowing up, since their
        overshoot saturates; the displacement bound in :meth:`step` catches a
        real blow-up.  Calibrated by python -m studies.numerics.calibrate_guard: the guard's
        dt is below the measured blow-up dt by a factor 2 or more.
        """
        return guard.stiffness(self)

    def max_stable_dt(self) -> float:
        """Largest dt the step-size guard accepts: ``2 / (mu * lambda_est)``."""
        lam, _ = self.stiffness()
        if lam <= 0:
            return math.inf
        return 2.0 / (self._mu * lam)

    def hessian_lambda_max(self, iters: int = 60, eps: float = 1e-6, seed: int = 0) -> float:
        """Largest eigenvalue of the energy Hessian at the current positions,
        by power iteration on Hessian-vector products (central differences
        of the analytic force, topology held fixed).  For checking the
        step-size guard; costs ``2 * iters`` force evaluations.

        :param iters: power iterations.
        :param eps: the finite-difference step.
        :param seed: the start vector's seed.
        :returns: the estimate of the largest eigenvalue.
        """
        return guard.hessian_lambda_max(self, iters, eps, seed)

    def step(self, n_steps: int = 1, dt: float = 0.01, substep: bool = False,
             max_substeps: int | None = None) -> Tissue:
        """Advance ``n_steps`` steps of length ``dt``.

        The step-size guard refuses a ``dt`` above :meth:`max_stable_dt`
        (``ValueError`` naming the bound) unless ``substep=True``, in which case
        each step is split into equal substeps under the bound.  With growth,
        a largest ``(rb + rd) dt`` above ``RATE_DT_MAX`` (rates at the start of
        the call) warns with :class:`RateWarning`, or with ``substep=True``
        splits the steps until it is below.  With ``substep=True`` both guards
        are re-evaluated every ``GUARD_EVERY`` steps (the geometry, and so the
        stiffness, changes within a call); without it, a call whose geometry
        ended above the guard's bound warns with :class:`GuardWarning`.  A
        step that produces a non-finite value or moves a cell more than
        ``MAX_DISP`` mean spacings raises :class:`SimulationError` and leaves
        the tissue as it was before this call.

        Work budget: with ``substep=True`` a step is split into at most
        ``max_substeps`` substeps (default ``MAX_SUBSTEPS`` = 1000, i.e. a
        geometry up to 1000x stiffer than ``dt`` allows).  A call that would
        need more is refused up front (``ValueError`` with the count it would
        take); one whose geometry stiffens past the budget within the call
        raises ``SimulationError`` (kind "budget") and leaves the tissue as it
        was before the call.  Raise ``max_substeps`` to allow more work.

        Ctrl-C: the compiled loop returns to Python every ``CHUNK_CELL_STEPS``
        cell-steps (bitwise neutral), so ``KeyboardInterrupt`` arrives within
        about a second; the tissue is then as it was before this call.

        :param n_steps: steps.
        :param dt: the step length.
        :param substep: split a step above the guard's bound into substeps instead of refusing it.
        :param max_substeps: the most substeps per step (default ``MAX_SUBSTEPS``).
        :returns: the tissue itself.
        :raises ValueError: ``dt`` above the bound without ``substep``.
        :raises SimulationError: the step blew up or broke a bound (naming the step, the cell and the bound).
        """
        return guard.step(self, n_steps, dt, substep, max_substeps)

    @property
    def adaptive(self):
        """Adaptive step control (default True): a step whose move still inverts a triangle of the kept
        triangulation after 1024 uniform substeps is redone with substeps sized to what the triangulation can
        follow (each goes half way to the first inversion, :func:`.rescue.adaptive_step`) instead of ending
        early with a global rebuild; a "rebuild storm" error remains the last resort.  A no-op on every step
        that needs no rescue, so trajectories at normal settings are bitwise the same either way.  Counted in
        ``stats["adaptive_steps"]`` / ``["adaptive_substeps"]``."""
        return self._adaptive

    @adaptive.setter
    def adaptive(self, on):
        if not isinstance(on, (bool, np.bool_)):
            raise invalid("adaptive", on, "True or False")
        self._adaptive = bool(on)

    @property
    def flip_budget(self) -> int | None:
        """Most Delaunay flips one step may do, over all its repairs (its tracked, refined or adaptive
        substeps, its divisions and deaths); None (default): ``dynamics.FLIP_BUDGET_PER_CELL * n +
        dynamics.FLIP_BUDGET_BASE`` at the call's starting ``n`` (10 n + 1000).  A step above it raises
        ``SimulationError(kind="flips")`` naming the step, the last edge flipped, the count and the bound,
        and the tissue is left as it was before the call (a repair that cycles is a bug, not a workload)."""
        return self._flip_budget

    @flip_budget.setter
    def flip_budget(self, k):
        if k is not None and (isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 1):
            raise invalid("flip_budget", k, "None or an integer >= 1")
        self._flip_budget = None if k is None else int(k)

    @property
    def growth(self) -> Growth | None:
        """The :class:`~tissue_env.sim.growth.Growth` in force, or None (no birth or death)."""
        return self._growth

    @growth.setter
    def growth(self, g: Growth | None) -> None:
        if g is not None and not isinstance(g, Growth):
            raise ValueError(f"growth = {g!r} must be a Growth or None")
        if g is not None:
            g.mutation_table(len(self._types))  # its type indices must exist here
        self._growth = g

    @property
    def threads(self) -> int | str:
        """Threads used by :meth:`step`: an integer (default 1) or ``"auto"``.

        With more than one thread the scatter passes run in fixed chunks:
        deterministic and independent of the thread count, but different
        from the single-thread kernels at round-off, so bitwise
        reproducibility holds per setting.  ``"auto"`` uses all of numba's
        threads (``NUMBA_NUM_THREADS``) while ``n >= driver.PAR_MIN_CELLS``, else
        one: python -m studies.speed.bench_sim measured two threads slower than one
        below 4096 cells.  It never looks at the machine's load (a trajectory
        must not depend on what else runs): on a shared machine, set an
        integer, or ``NUMBA_NUM_THREADS``.
        """
        return self._threads

    @threads.setter
    def threads(self, k: int | str) -> None:
        mx = numba.config.NUMBA_NUM_THREADS
        if k == "auto":
            self._threads = "auto"
            return
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= mx:
            raise invalid("threads", k, f"an integer in 1..{mx} or 'auto'")
        self._threads = int(k)

    # ---------------------------------------------------- local insert/remove
    def add_cell(self, near: int, offset: ArrayLike, cell_type: int | None = None, angle: float = 0.0) -> int:
        """Insert a cell at ``positions[near] + offset`` (local update of the
        triangulation).  Returns the new cell's index (``n - 1`` after).

        :param near: the index of the cell the new one is placed beside.
        :param offset: the new cell's displacement from it.
        :param cell_type: its type (default: that of ``near``).
        :param angle: its polarity angle.
        :returns: the new cell's index.
        """
        return edits.add_cell(self, near, offset, cell_type, angle)

    def remove_cell(self, i: int) -> None:
        """Remove cell ``i``; the last cell takes index ``i``.  Local update.

        :param i: the cell's index.
        """
        edits.remove_cell(self, i)

    # -------------------------------------------------------------- save/load
    def copy(self) -> Tissue:
        t = Tissue._from_state(self._state())
        t.threads = self.threads
        t.adaptive = self.adaptive
        t.flip_budget = self.flip_budget
        return t

    def reseed(self, seed, angles: ArrayLike | None = None) -> Tissue:
        """Give this tissue the noise stream of ``seed`` (as a tissue built
        with that seed gets) and, if given, new polarity angles (n finite
        numbers); the step counter restarts at 0.  With :meth:`copy`, a way to
        start many episodes from one relaxed tissue without rebuilding its
        triangulation.

        :param seed: the new noise stream's seed.
        :param angles: None, or n finite polarity angles.
        :returns: the tissue itself.
        """
        construct.reseed(self, seed, angles)
        return self

    def save(self, path: str | os.PathLike) -> None:
        """Write the whole state (positions, angles, triangulation, RNG counter) to ``path`` (.npz), atomically:
        to a temporary name in the same folder, then renamed over ``path``, so a process killed while it saves
        leaves the previous file whole (or none), never a truncated one.

        :param path: the file to write (the suffix is kept as given)."""
        savefile.write(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Tissue:
        """A tissue saved by :meth:`save`.  Every field is validated first (:mod:`.savefile`: shapes, dtypes,
        index ranges, a consistent torus triangulation, parameters, version); a bad or foreign file raises
        ``ValueError`` naming the field, and no kernel ever sees its arrays.

        :param path: the save file.
        :returns: the tissue.
        :raises ValueError: a bad or foreign file, naming the field.
        """
        return savefile.read(cls, path, MIN_CELLS)

    def __repr__(self):
        return f"Tissue(n={self._n}, box=({self._Lx:g}, {self._Ly:g}), types={len(self._types)}, step={self._step})"
