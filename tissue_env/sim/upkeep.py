"""The :class:`~.tissue.Tissue`'s upkeep, apart from its public API: what it holds besides the state, when its
geometry arrays are current, its global rebuild, the snapshot a failed step call is undone to, and the hooks
to the drivers (:mod:`.driver`, :mod:`.savefile`).  :class:`TissueUpkeep` is the Tissue's base class; none
of its methods is public.
"""
from __future__ import annotations

from . import driver, savefile, state
from . import mechanics as mech
from . import triangulation as tg
from .codes import C_FLIPS, C_REASON, OK, reason_text
from .construct import MIN_CELLS
from .errors import SimulationError
from .params import COL
from .repair import ensure_delaunay, refresh_geometry

_SWITCH_COLS = [COL["gamma"], COL["v0"], COL["Dr"]]   # the terms _set_table switches on


class TissueUpkeep:
    """The private methods of :class:`~.tissue.Tissue` (its base class; the module docstring)."""

    # ------------------------------------------------------------- settings
    def _runtime(self):
        """What a tissue holds besides its state (settings, caches, timers): set once, by __init__ and by
        _from_state (the one path that skips __init__)."""
        self._geom_ok = False        # the geometry arrays (state.GEOMETRY) match the positions; see _moved
        self._coef_only = False      # ... but for the coefficients and forces, after a new table (_retabled)
        self._kernel_s = 0.0
        self._sec_per_step = None    # cost of a step on this tissue, measured on its last compiled chunk
        self._lazy_caps = {}         # state.LAZY group -> the capacity its arrays were made for
        self._growth = None
        self._threads = 1
        self._adaptive = True
        self._flip_budget = None     # flips per step allowed (None: dynamics.FLIP_BUDGET_PER_CELL n + ..._BASE)
        self._step_key = self._step_cfg = None   # driver.step_settings' cache

    def _set_table(self, table):
        """The parameter table, and what the step loop switches on from it (computed once per change):
        ``_uses`` = (perimeter term, motility, polarity noise), ``_v0max`` for the displacement guard.

        :param table: the packed parameter table (params.pack_types)."""
        self._table = table
        on = (table[:, _SWITCH_COLS] != 0).any(axis=0)
        use_perim, use_motility = bool(on[0]), bool(on[1])
        use_noise = use_motility and bool(on[2])
        self._uses = (use_perim, use_motility, use_noise)
        self._v0max = float(table[:, COL["v0"]].max())

    def _alloc(self, cap):
        """(Re)allocate the state arrays for ``cap`` cells (:func:`.state.alloc`).

        :param cap: the capacity."""
        state.alloc(self, cap)

    # ------------------------------------------------------------- geometry
    def _moved(self):
        """The one way to say the state changed: the geometry (areas, forces, ...) is recomputed before the
        next observable or step (:meth:`_geometry`)."""
        self._geom_ok = False
        self._coef_only = False

    def _retabled(self):
        """The parameter table changed and the positions did not: of a current geometry only the coefficients
        and forces are recomputed (:func:`~.mechanics.retable`; the same values as a full recomputation)."""
        if self._geom_ok:
            self._geom_ok = False
            self._coef_only = True

    def _current(self):
        """The step loop left the geometry arrays current at the positions it ended at (driver.advance)."""
        self._geom_ok = True

    def _geometry(self):
        """Bring the geometry arrays up to date with the positions (one compiled call; a global rebuild when
        the triangulation cannot be repaired or a triangle is inverted)."""
        if not self._geom_ok and self._coef_only:
            mech.retable(*self._records[:2], self._n, self._table, self._uses[0])
            self._coef_only = False
            self._geom_ok = True
        if not self._geom_ok:
            n = self._n
            self._counts[:] = 0
            st, bad = refresh_geometry(*self._records, n, self._table, self._Lx, self._Ly, self._uses[0],
                                       10 * n + 1000)
            self._stats["flips"] += int(self._counts[C_FLIPS])
            if st != OK or bad >= 0:
                self._rebuild(reason_text(self._counts[C_REASON]) if st != OK else "orientation")
                return self._geometry()
            self._geom_ok = True

    # ------------------------------------------------------------- topology
    def _rebuild(self, reason):
        """A global rebuild of the triangulation (:func:`.triangulation.rebuild`), counted with ``reason``.

        :param reason: why, as the stats' rebuild log records it."""
        tg.rebuild(self, reason)

    def _check_topology(self):
        """After a global rebuild: the few flips a jittered build may leave for the true points, else an error.

        :raises SimulationError: the triangulation cannot be repaired (kind "rebuild")."""
        n = self._n
        self._counts[:] = 0
        st = ensure_delaunay(*self._records, n, self._Lx, self._Ly, 10 * n + 1000, None)
        self._stats["flips"] += int(self._counts[C_FLIPS])
        if st != OK:
            raise SimulationError("triangulation could not be repaired after a rebuild", bound="Delaunay",
                                  kind="rebuild")

    # ------------------------------------------------------ stepping, undo
    def _snapshot(self):
        """What undoing a step call restores.

        :returns: the state's rows in use, the step counter and the stats."""
        return (self._n, state.arrays(self, self._n), self._step,
                dict(self._stats, rebuild_reasons=list(self._stats["rebuild_reasons"])))

    def _restore(self, snap):
        """Undo to a :meth:`_snapshot`.

        :param snap: the snapshot."""
        self._n, arrays, self._step, self._stats = snap
        state.put(self, arrays)
        self._moved()

    def _thread_count(self):
        """The threads a step call uses (:func:`.driver.thread_count`).

        :returns: the thread count."""
        return driver.thread_count(self)

    def _advance(self, total, dt):
        """``total`` steps of ``dt`` with no guard (step() checks first; calibrations and tests bypass it).

        :param total: the steps.
        :param dt: the step."""
        driver.advance(self, total, dt, MIN_CELLS)

    # ------------------------------------------------------------ save/load
    def _state(self):
        """The whole state as a save file holds it (:func:`.savefile.to_state`).

        :returns: the saved state."""
        return savefile.to_state(self)

    @classmethod
    def _from_state(cls, saved):
        """A tissue from a saved state (:func:`.savefile.from_state`), validated first.

        :param saved: the saved state.
        :returns: the tissue."""
        return savefile.from_state(cls, saved)
