"""The :class:`Tissue`: state of an SPV tissue on a periodic box."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import warnings
from collections.abc import Sequence
from types import MappingProxyType

import numba
import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from . import mechanics as mech
from . import triangulation as tg
from .dynamics import BLOWUP, GUARD_SCALE, TOO_FEW, TOO_MANY, TOO_MANY_EVENTS, ensure_delaunay, run_steps
from .growth import LAWS, NEED_GROW, SAMPLERS, Growth
from .growth import rates as grates
from .errors import SimulationError
from .params import COL, FIELDS, CellType, pack_types
from .rng import key_from_seed

MIN_CELLS = 8           # fewest cells accepted (tests/test_triangulation.py builds and runs it)
MIN_SEPARATION = 1e-5   # in mean cell spacings sqrt(box area / n): closer pairs repel harder than 1024
                        # substeps resolve (scripts/studies/stability.py: 1e-6 blew up in 1 of 3 starts, 1e-5 never)
MAX_DISP = 1.0          # largest displacement of one cell in one step, in cell spacings
_RING_MAX = 64
REBUILD_STORM = 50      # more global rebuilds than this in one call, and more than 1 per 2 steps: stop
GUARD_EVERY = 200       # with substep=True, the guard is re-evaluated every this many steps within a call
RATE_DT_MAX = 0.1       # (rb + rd) dt above this warns, or substeps with substep=True
PAR_MIN_CELLS = 4096    # below this, threads="auto" runs single-threaded (scripts/bench/bench_sim.py)
MAX_SUBSTEPS = 1000     # default budget of step(..., substep=True): substeps per step (max_substeps= changes it)
CHUNK_CELL_STEPS = 100_000  # one compiled call runs at most this many cell-(sub)steps (~20 ms at 0.2 us per
                            # cell-step, ~0.6 s with fast turnover), so Ctrl-C interrupts a long step() within ~1 s;
                            # splitting a run into calls is bitwise neutral (dynamics.ensure_delaunay)
CHUNK_SECONDS = 0.3     # ... and at most this long at the tissue's last measured cost per step (down to 1 step)


def _real_array(name, x):
    """``x`` as a float64 array, refusing what is not real numbers (complex, strings, objects, None)."""
    raw = np.asarray(x)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers; got dtype {raw.dtype}; allowed: int or float values")
    return raw.astype(np.float64)


def _box_pair(box):
    try:
        b = np.atleast_1d(_real_array("box", box))
    except ValueError as e:
        raise ValueError(f"box = {box!r} is invalid: {e}") from None
    if b.shape == (1,):
        b = np.array([b[0], b[0]])
    if b.shape != (2,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise ValueError(f"box = {box!r} is invalid; allowed: a positive finite side L or a pair (Lx, Ly)")
    return float(b[0]), float(b[1])


def _morton_order(xy, Lx, Ly):
    """Order points along a Z curve (locality for the kernels)."""
    q = np.empty((len(xy), 2), dtype=np.uint64)
    q[:, 0] = np.clip(xy[:, 0] / Lx * 65535, 0, 65535).astype(np.uint64)
    q[:, 1] = np.clip(xy[:, 1] / Ly * 65535, 0, 65535).astype(np.uint64)
    code = np.zeros(len(xy), dtype=np.uint64)
    for b in range(16):
        code |= ((q[:, 0] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b)
        code |= ((q[:, 1] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b + 1)
    return np.argsort(code, kind="stable")


class RateWarning(RuntimeWarning):
    """Birth/death rate times dt is not small: the event samplers' frozen-rate error is not negligible."""


class GuardWarning(RuntimeWarning):
    """The geometry stiffened within a step() call beyond the step-size guard's bound."""


class Tissue:
    """A confluent tissue of Voronoi cells in a periodic rectangular box.

    Construct with :meth:`random`, :meth:`from_positions` or
    :meth:`hexagonal`.  Observables are computed on demand from the current
    positions; :meth:`step` advances the overdamped active dynamics.  All
    array attributes return fresh copies.

    Units: lengths in units of the initial mean cell spacing (so a box of side
    ``sqrt(n)`` has mean cell area 1), time in units of ``1 / (mu K_r)``.
    """

    # ------------------------------------------------------------------ build
    def __init__(self, positions, box, cell_types, types, seed=0, angles=None, mu=1.0):
        Lx, Ly = _box_pair(box)
        types = tuple(types)
        table = pack_types(types)
        try:
            xy = _real_array("positions", positions)
        except (ValueError, TypeError) as e:  # ragged lists: numpy refuses them
            raise ValueError(f"positions: {e}") from None
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"positions must have shape (n, 2); got {xy.shape}")
        n = len(xy)
        if n < MIN_CELLS:
            raise ValueError(f"n = {n} cells is too few; allowed: n >= {MIN_CELLS} (periodic triangulation)")
        if not np.all(np.isfinite(xy)):
            bad = int(np.nonzero(~np.isfinite(xy).all(1))[0][0])
            raise ValueError(f"positions[{bad}] = {xy[bad].tolist()} is not finite; allowed: finite coordinates")
        ct = np.asarray(cell_types)
        if ct.dtype.kind not in "iuf":
            raise ValueError(f"cell_types must be integer indices into types; got dtype {ct.dtype}")
        if ct.shape != (n,):
            raise ValueError(f"cell_types must have shape ({n},); got {ct.shape}")
        if not np.issubdtype(ct.dtype, np.integer):
            if not np.all(np.isfinite(ct)) or np.any(ct != np.round(ct)):
                raise ValueError("cell_types must be integer indices into types")
        ct = ct.astype(np.int64)
        if ct.min() < 0 or ct.max() >= len(types):
            raise ValueError(f"cell_types hold {int(ct.min())}..{int(ct.max())}; allowed: 0..{len(types) - 1}")
        if angles is None:
            ang = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0]).uniform(0, 2 * np.pi, n)
        else:
            ang = _real_array("angles", angles)
            if ang.shape != (n,) or not np.all(np.isfinite(ang)):
                raise ValueError(f"angles must be {n} finite numbers")
        mu = float(mu)
        if not (math.isfinite(mu) and mu > 0):
            raise ValueError(f"mu = {mu!r} is invalid; allowed: (0, inf), finite")
        xy = xy.copy()
        xy[:, 0] = np.mod(xy[:, 0], Lx)
        xy[:, 1] = np.mod(xy[:, 1], Ly)
        xy[xy[:, 0] >= Lx, 0] = 0.0
        xy[xy[:, 1] >= Ly, 1] = 0.0
        spacing = math.sqrt(Lx * Ly / n)
        tree = cKDTree(xy, boxsize=[Lx, Ly])
        dmin, _ = tree.query(xy, k=2)
        i = int(np.argmin(dmin[:, 1]))
        if dmin[i, 1] < MIN_SEPARATION * spacing:
            raise ValueError(
                f"positions[{i}] is {dmin[i, 1]:.3g} from its nearest neighbour; allowed: separation >= "
                f"{MIN_SEPARATION:g} x mean spacing = {MIN_SEPARATION * spacing:.3g}")
        self._Lx, self._Ly = Lx, Ly
        self._types = types
        self._table = table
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
        self._rebuild("initial")
        self._stats["rebuilds"] = 0
        self._stats["rebuild_reasons"] = []
        self._geom_ok = False
        self._kernel_s = 0.0

    def _alloc(self, cap):
        old = getattr(self, "_pos", None)
        self._cap = cap
        tcap = 2 * cap
        fields = {
            "_pos": ((cap, 2), np.float64), "_pol": ((cap, 2), np.float64), "_ctype": ((cap,), np.int32),
            "_tri": ((tcap, 3), np.int32), "_off": ((tcap, 3, 2), np.int8), "_adj": ((tcap, 3), np.int32),
            "_cc": ((cap,), np.int32),
            "_dvec": ((tcap, 3, 2), np.float64), "_area": ((cap,), np.float64), "_perim": ((cap,), np.float64),
            "_ka": ((cap,), np.float64), "_gp": ((cap,), np.float64),
            "_evec": ((tcap, 3, 2), np.float64), "_il": ((tcap, 3), np.float64),
            "_force": ((cap, 2), np.float64), "_shift": ((cap, 2), np.int64),
            "_pos_prev": ((cap, 2), np.float64), "_pos_euler": ((cap, 2), np.float64),
        }
        for name, (shape, dt) in fields.items():
            new = np.zeros(shape, dtype=dt)
            if old is not None:
                cur = getattr(self, name)
                m = min(len(cur), shape[0])
                new[:m] = cur[:m]
            setattr(self, name, new)
        self._stack = np.zeros(6 * cap + 64, dtype=np.int32)
        self._touched = np.zeros(4 * cap + 64, dtype=np.int32)
        # flips, touched, reason, refined, births, deaths, adaptive steps, adaptive substeps, mutations
        self._counts = np.zeros(9, dtype=np.int64)
        self._ringbuf = np.zeros(_RING_MAX, dtype=np.int32)

    @classmethod
    def random(cls, n: int, types: Sequence[CellType] | None = None, fractions: Sequence[float] | None = None,
               seed: int = 0, box: float | ArrayLike | None = None, mu: float = 1.0, min_separation: float = 0.3,
               lloyd: int = 3) -> Tissue:
        """``n`` cells at random positions in a box of side ``sqrt(n)`` (or
        ``box``); cell types drawn in exact proportions ``fractions``.

        Positions are uniform, re-drawn until no two cells are closer than
        ``min_separation`` mean spacings (default 0.3, a hard-core packing
        fraction of 0.07), then moved ``lloyd`` times to the centroids of
        their Voronoi cells (default 3).  Voronoi forces grow like 1/distance
        for nearly coincident cells and the Hessian's largest eigenvalue of a
        hard-core random start is ~50 K + ~500 gamma, so a plain uniform start
        (``min_separation=0, lloyd=0``) fails the step-size guard at
        dt = 0.01 until relaxed; three Lloyd steps bring it to ~10 K + ~40 gamma.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise ValueError(f"n = {n!r} must be an integer >= {MIN_CELLS}")
        n = int(n)
        if n < MIN_CELLS:
            raise ValueError(f"n = {n} cells is too few; allowed: n >= {MIN_CELLS} (periodic triangulation)")
        types = [CellType()] if types is None else list(types)
        if fractions is None:
            fractions = [1.0] + [0.0] * (len(types) - 1)
        fr = np.asarray(fractions, dtype=np.float64)
        if fr.shape != (len(types),):
            raise ValueError(f"fractions has {fr.size} entries for {len(types)} types")
        if not np.all(np.isfinite(fr)) or np.any(fr < 0) or abs(fr.sum() - 1.0) > 1e-9:
            raise ValueError(f"fractions = {fr.tolist()} are invalid; allowed: non-negative, summing to 1")
        Lx, Ly = _box_pair(math.sqrt(n) if box is None else box)
        ms = float(min_separation)
        if not (math.isfinite(ms) and 0 <= ms <= 0.6):
            raise ValueError(f"min_separation = {min_separation!r} is invalid; allowed: [0, 0.6] mean spacings")
        rng = np.random.default_rng(seed)
        xy = rng.uniform(0, 1, (n, 2)) * [Lx, Ly]
        r = ms * math.sqrt(Lx * Ly / n)
        for _ in range(1000):
            if r == 0:
                break
            pairs = cKDTree(xy, boxsize=[Lx, Ly]).query_pairs(r, output_type="ndarray")
            if len(pairs) == 0:
                break
            redo = np.unique(pairs[:, 1])
            xy[redo] = rng.uniform(0, 1, (len(redo), 2)) * [Lx, Ly]
            xy[xy[:, 0] >= Lx, 0] = 0.0
            xy[xy[:, 1] >= Ly, 1] = 0.0
        xy = xy[_morton_order(xy, Lx, Ly)]
        counts = np.floor(fr * n).astype(int)
        rest = n - counts.sum()
        order = np.argsort(-(fr * n - counts), kind="stable")
        counts[order[:rest]] += 1
        ct = rng.permutation(np.repeat(np.arange(len(types)), counts))
        if isinstance(lloyd, bool) or not isinstance(lloyd, (int, np.integer)) or lloyd < 0:
            raise ValueError(f"lloyd = {lloyd!r} is invalid; allowed: an integer >= 0")
        t = cls(xy, (Lx, Ly), ct, types, seed=seed, mu=mu)
        for _ in range(int(lloyd)):
            t._lloyd_step()
        t._stats["rebuilds"] = 0
        t._stats["rebuild_reasons"] = []
        return t

    def _lloyd_step(self):
        """Move every cell to the centroid of its Voronoi cell (construction only)."""
        self._geometry()
        n = self._n
        c = np.empty((n, 2))
        mech.centroids(self._tri, self._adj, 2 * n, n, self._dvec, self._area, c)
        self._pos[:n] += c
        self._rebuild("lloyd")

    @classmethod
    def from_positions(cls, xy: ArrayLike, box: float | ArrayLike, cell_types: ArrayLike | None = None,
                       types: Sequence[CellType] | None = None, seed: int = 0, angles: ArrayLike | None = None,
                       mu: float = 1.0) -> Tissue:
        """Cells at given positions (wrapped into the box)."""
        types = [CellType()] if types is None else list(types)
        try:
            arr = np.asarray(xy)
        except (ValueError, TypeError) as e:
            raise ValueError(f"positions: {e}; allowed: an (n, 2) array of real numbers") from None
        n = len(arr) if arr.ndim else 0
        if cell_types is None:
            cell_types = np.zeros(n, dtype=np.int64)
        return cls(xy, box, cell_types, types, seed=seed, angles=angles, mu=mu)

    @classmethod
    def hexagonal(cls, nx: int, ny: int, types: Sequence[CellType] | None = None, cell_types: ArrayLike | None = None,
                  seed: int = 0, area: float = 1.0, mu: float = 1.0) -> Tissue:
        """A perfect hexagonal lattice of ``nx * ny`` cells of area ``area``
        (``ny`` even) in a rectangular box ``nx d x ny d sqrt(3)/2``."""
        for name, v in (("nx", nx), ("ny", ny)):
            if not isinstance(v, (int, np.integer)) or v < 3:
                raise ValueError(f"{name} = {v!r} is invalid; allowed: an integer >= 3")
        if ny % 2:
            raise ValueError(f"ny = {ny} is invalid; allowed: an even integer (rows alternate)")
        area = float(area)
        if not (math.isfinite(area) and area > 0):
            raise ValueError(f"area = {area!r} is invalid; allowed: (0, inf)")
        d = math.sqrt(2.0 * area / math.sqrt(3.0))
        h = d * math.sqrt(3.0) / 2.0
        ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
        x = (ii + 0.5 * (jj % 2) + 0.25) * d
        y = (jj + 0.5) * h
        xy = np.stack([x.ravel(), y.ravel()], 1)
        return cls.from_positions(xy, (nx * d, ny * h), cell_types, types, seed=seed, mu=mu)

    # ------------------------------------------------------------- topology
    def _rebuild(self, reason):
        n = self._n
        tg.wrap(self._pos, self._tri, self._off, n, 2 * n, self._Lx, self._Ly, self._shift)
        try:
            tri, off, adj, cc, _ = tg.build(self._pos[:n].copy(), self._Lx, self._Ly)
        except tg.TriangulationError as exc:
            raise ValueError(str(exc)) from None
        self._tri[: 2 * n] = tri
        self._off[: 2 * n] = off
        self._adj[: 2 * n] = adj
        self._cc[:n] = cc
        self._stats["rebuilds"] += 1
        self._stats["rebuild_reasons"].append((self._step, reason))
        # a jittered build may leave a few edges to flip for the true points
        self._check_topology(allow_rebuild=False)
        self._geom_ok = False

    def _check_topology(self, allow_rebuild=True):
        n = self._n
        self._counts[:] = 0
        st = ensure_delaunay(self._pos, self._tri, self._off, self._adj, self._cc, n, self._Lx, self._Ly,
                             self._dvec, self._stack, self._touched, self._counts, 10 * n + 1000, None)
        self._stats["flips"] += int(self._counts[0])
        if st != tg.OK:
            if not allow_rebuild:
                raise SimulationError("triangulation could not be repaired after a rebuild", bound="Delaunay",
                                      kind="rebuild")
            self._rebuild(tg.REASONS.get(int(self._counts[2]), "unknown"))

    def _geometry(self):
        if not self._geom_ok:
            self._check_topology()
            n = self._n
            use_perim = bool(np.any(self._table[:, COL["gamma"]] != 0))
            bad = mech.compute_all(self._pos, self._tri, self._off, self._adj, self._cc, n, self._ctype,
                                   self._table, self._Lx, self._Ly, use_perim, self._dvec, self._evec,
                                   self._il, self._area, self._perim, self._ka, self._gp, self._force)
            if bad >= 0:
                self._rebuild("orientation")
                return self._geometry()
            self._geom_ok = True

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
        self._geom_ok = False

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
        self._table = table
        self._geom_ok = False

    @property
    def time_steps(self) -> int:
        """Number of integration steps taken so far (the RNG counter)."""
        return self._step

    @property
    def stats(self) -> dict:
        """Counters: flips, rebuilds (global fallbacks after construction, with
        their steps and reasons), steps, refined_steps (steps redone as
        substeps because the plain Euler move inverted a triangle or broke the
        displacement bound), births, deaths, mutations (daughters that changed
        type at division)."""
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
        self._geometry()
        n = self._n
        wrapped = self.positions
        shift = np.rint((self._pos[:n] - wrapped) / self.box).astype(np.int32)
        tri = self._tri[: 2 * n].copy()
        return tri, self._off[: 2 * n] + shift[tri]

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
        self._geometry()
        t = self._table[self._ctype[: self._n]]
        a = self._area[: self._n]
        p = self._perim[: self._n]
        return -t[:, COL["K"]] * (a - t[:, COL["a0"]]) - t[:, COL["gamma"]] * p * (p - t[:, COL["p0"]]) / (2 * a)

    def rates(self, growth: Growth | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Birth and death rates ``(rb, rd)`` per cell under ``growth`` (default:
        the tissue's own), from the current geometry."""
        g = self.growth if growth is None else growth
        if g is None:
            raise ValueError("rates: the tissue has no growth; pass growth=Growth(...)")
        self._geometry()
        n = self._n
        rb = np.empty(n)
        rd = np.empty(n)
        grates(n, self._ctype, self._table, self._area, self._perim, LAWS[g.law], g.P_h, rb, rd)
        return rb, rd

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

    def _rings(self):
        """Corner ids around every cell (a ring buffer that grows: a cell may have any number of neighbours)."""
        buf = np.zeros(_RING_MAX, dtype=np.int32)
        out = []
        for v in range(self._n):
            while True:
                m = tg.ring(v, self._cc, self._adj, self._tri, buf)
                if m >= 0:
                    break
                if len(buf) >= 6 * self._n:
                    raise SimulationError(f"cell {v}: its ring of triangles does not close (corrupt triangulation)",
                                          cell=v, bound="closed rings", kind="rebuild")
                buf = np.zeros(min(2 * len(buf), 6 * self._n), dtype=np.int32)
            out.append(buf[:m].copy())
        return out

    def neighbors(self) -> list[np.ndarray]:
        """List of arrays: the Voronoi neighbours of each cell, counter-clockwise (any number of them)."""
        self._geometry()
        return [self._tri[c // 3, (c % 3 + 1) % 3].astype(np.int64) for c in self._rings()]

    def polygons(self) -> list[np.ndarray]:
        """List of (m, 2) arrays: the Voronoi polygon of each cell,
        counter-clockwise, unwrapped around the cell centre in ``positions``."""
        self._geometry()
        pos = self.positions
        return [pos[v] + self._dvec[c // 3, c % 3] for v, c in enumerate(self._rings())]

    # -------------------------------------------------------------- dynamics
    def stiffness(self) -> tuple[float, int]:
        """(lambda, type): the step-size guard's bulk stiffness and the cell
        type that sets it.

        ``lambda = GUARD_SCALE * max over types of the median over that type's
        cells of mechanics.local_stiffness``.  The median measures the bulk:
        isolated stiff pockets (a near-coincident pair in the fluid) exceed
        their local limit at the paper's dt without blowing up, since their
        overshoot saturates; the displacement bound in :meth:`step` catches a
        real blow-up.  Calibrated by scripts/studies/calibrate_guard.py: the guard's
        dt is below the measured blow-up dt by a factor 2 or more.
        """
        self._geometry()
        n = self._n
        work = np.empty(n)
        mech.local_stiffness(self._tri, 2 * n, n, self._ctype, self._table, self._dvec, self._evec,
                             self._il, self._ka, self._gp, work)
        med = np.empty(len(self._types))
        mech.type_medians(work, self._ctype, n, len(self._types), med)
        best, arg = 0.0, 0
        for ty in range(len(self._types)):
            if np.isfinite(med[ty]) and med[ty] > best:
                best, arg = float(med[ty]), ty
        return GUARD_SCALE * best, arg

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
        step-size guard; costs ``2 * iters`` force evaluations."""
        n = self._n
        self._geometry()
        base = self._pos[:n].copy()
        use_perim = bool(np.any(self._table[:, COL["gamma"]] != 0))
        rng = np.random.default_rng(seed)
        x = rng.standard_normal((n, 2))
        x /= np.linalg.norm(x)
        lam = 0.0

        def force_at(p):
            self._pos[:n] = p
            mech.compute_all(self._pos, self._tri, self._off, self._adj, self._cc, n, self._ctype, self._table,
                             self._Lx, self._Ly, use_perim, self._dvec, self._evec, self._il, self._area,
                             self._perim, self._ka, self._gp, self._force)
            return self._force[:n].copy()

        try:
            for _ in range(iters):
                hx = -(force_at(base + eps * x) - force_at(base - eps * x)) / (2 * eps)
                lam = float(np.sum(hx * x))
                nrm = np.linalg.norm(hx)
                if nrm == 0:
                    break
                x = hx / nrm
        finally:
            self._pos[:n] = base
            self._geom_ok = False
        return abs(lam)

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
        """
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ValueError(f"n_steps = {n_steps!r} is invalid; allowed: an integer >= 0")
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} is invalid; allowed: (0, inf), finite")
        if max_substeps is None:
            max_substeps = MAX_SUBSTEPS
        if isinstance(max_substeps, bool) or not isinstance(max_substeps, (int, np.integer)) or max_substeps < 1:
            raise ValueError(f"max_substeps = {max_substeps!r} is invalid; allowed: an integer >= 1")
        if n_steps == 0:
            return self
        k = self._substeps(dt, substep, int(max_substeps), int(n_steps))  # refuses before anything changes
        if not substep or n_steps <= GUARD_EVERY:
            self._advance(int(n_steps) * k, dt / k)
            if not substep:
                self._warn_if_stiffened(dt)
            return self
        # substep=True over many steps: re-check the guard every GUARD_EVERY steps, since the geometry (and so
        # the stiffness) can change within a call; on a blow-up the whole call is undone, as documented
        snap = self._snapshot()
        done = 0
        try:
            while done < n_steps:
                m = min(GUARD_EVERY, int(n_steps) - done)
                if done:
                    k = self._substeps(dt, True, int(max_substeps), int(n_steps), done=done)
                self._advance(m * k, dt / k)
                done += m
        except SimulationError as e:
            if e.kind in ("blowup", "rebuild", "budget"):
                self._restore(snap)
                self._geom_ok = False
            raise
        except KeyboardInterrupt:
            self._restore(snap)
            self._geom_ok = False
            raise
        return self

    def _warn_if_stiffened(self, dt):
        lam, ty = self.stiffness()
        if lam > 0 and dt > 2.0 / (self._mu * lam):
            warnings.warn(f"the geometry stiffened during this call: dt = {dt:g} is now above the step-size guard's "
                          f"bound {2.0 / (self._mu * lam):.3g} (type {ty}); steps were kept stable by refinement and "
                          f"rebuilds ({self._stats['rebuilds']} so far), which is slow: lower dt or pass substep=True",
                          GuardWarning, stacklevel=3)

    def _substeps(self, dt, substep, budget=MAX_SUBSTEPS, n_steps=1, done=0):
        """Substeps per step the guards ask for (1 if none), or ValueError (before the call; with ``done`` > 0,
        within it: SimulationError) when that is above ``budget``."""
        v0max = float(self._table[:, COL["v0"]].max())
        spacing = math.sqrt(self._Lx * self._Ly / self._n)
        if v0max * dt > MAX_DISP * spacing:
            raise ValueError(f"v0 * dt = {v0max:g} * {dt:g} = {v0max * dt:.3g} exceeds {MAX_DISP:g} mean cell "
                             f"spacing ({spacing:.3g}) per step; allowed: dt < {MAX_DISP * spacing / v0max:.3g}")
        lam, ty = self.stiffness()
        dt_max = math.inf if lam <= 0 else 2.0 / (self._mu * lam)
        k = 1
        if dt > dt_max:
            if not substep:
                tp = self._types[ty]
                raise ValueError(
                    f"dt = {dt:g} exceeds the stability bound dt_max = 2/(mu*lambda) = {dt_max:.4g} "
                    f"(lambda = {lam:.4g} from the current geometry and type {ty}: K = {tp.K:g}, "
                    f"gamma = {tp.gamma:g}); lower dt or pass substep=True")
            k = int(math.ceil(dt / dt_max))
        if self.growth is not None:
            rb, rd = self.rates()
            tot = rb + rd
            i = int(np.argmax(tot))
            rdt = float(tot[i]) * dt / k
            if rdt > RATE_DT_MAX:
                if substep:
                    k = int(math.ceil(k * rdt / RATE_DT_MAX))
                else:
                    warnings.warn(
                        f"rate * dt = {tot[i]:.3g} * {dt / k:g} = {rdt:.3g} at cell {i} exceeds {RATE_DT_MAX:g}: "
                        f"events are sampled with rates frozen over a step, so this step size biases them; "
                        f"lower dt or pass substep=True", RateWarning, stacklevel=3)
        if k > budget:
            msg = (f"dt = {dt:g} needs k = {k} substeps per step (stability bound {dt_max:.4g} from type {ty}"
                   f"{', and the birth/death rates' if self.growth is not None else ''}), {k * n_steps:,} for "
                   f"n_steps = {n_steps}: above the work budget max_substeps = {budget} per step; lower dt or the "
                   f"stiffness, or pass step(..., max_substeps={k}) (default tissue.MAX_SUBSTEPS)")
            if done:
                raise SimulationError(f"step {done} of this call: the geometry stiffened: {msg}; the tissue is as it "
                                      f"was before this call", step=done, bound=f"max_substeps = {budget}",
                                      kind="budget")
            raise ValueError(msg)
        return k

    def _snapshot(self):
        n = self._n
        return (n, self._pos[:n].copy(), self._pol[:n].copy(), self._ctype[:n].copy(), self._tri[: 2 * n].copy(),
                self._off[: 2 * n].copy(), self._adj[: 2 * n].copy(), self._cc[:n].copy(), self._step,
                dict(self._stats, rebuild_reasons=list(self._stats["rebuild_reasons"])))

    def _restore(self, snap):
        n = snap[0]
        self._n = n
        (_, self._pos[:n], self._pol[:n], self._ctype[:n], self._tri[: 2 * n], self._off[: 2 * n],
         self._adj[: 2 * n], self._cc[:n], self._step, self._stats) = snap
        self._geom_ok = False

    @property
    def adaptive(self):
        """Adaptive step control (default True): a step whose move still inverts a triangle of the kept
        triangulation after 1024 uniform substeps is redone with substeps sized to what the triangulation can
        follow (each goes half way to the first inversion, :func:`dynamics.adaptive_step`) instead of ending
        early with a global rebuild; a "rebuild storm" error remains the last resort.  A no-op on every step
        that needs no rescue, so trajectories at normal settings are bitwise the same either way.  Counted in
        ``stats["adaptive_steps"]`` / ``["adaptive_substeps"]``."""
        return getattr(self, "_adaptive", True)

    @adaptive.setter
    def adaptive(self, on):
        if not isinstance(on, (bool, np.bool_)):
            raise ValueError(f"adaptive = {on!r} is invalid; allowed: True or False")
        self._adaptive = bool(on)

    @property
    def growth(self) -> Growth | None:
        """The :class:`~tissue_env.sim.growth.Growth` in force, or None (no birth or death)."""
        return getattr(self, "_growth", None)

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
        threads (``NUMBA_NUM_THREADS``) while ``n >= PAR_MIN_CELLS``, else
        one: scripts/bench/bench_sim.py measured two threads slower than one
        below 4096 cells.  It never looks at the machine's load (a trajectory
        must not depend on what else runs): on a shared machine, set an
        integer, or ``NUMBA_NUM_THREADS``.
        """
        return getattr(self, "_threads", 1)

    @threads.setter
    def threads(self, k: int | str) -> None:
        mx = numba.config.NUMBA_NUM_THREADS
        if k == "auto":
            self._threads = "auto"
            return
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= mx:
            raise ValueError(f"threads = {k!r} is invalid; allowed: an integer in 1..{mx} or 'auto'")
        self._threads = int(k)

    def _thread_count(self):
        k = self.threads
        if k != "auto":
            return k
        mx = numba.config.NUMBA_NUM_THREADS
        return 1 if self._n < PAR_MIN_CELLS or mx < 2 else mx

    def _buffers(self, par):
        """run_steps' ``par``: None (one thread; the threaded kernels are then not compiled) or the buffers."""
        from .parallel import NCHUNK
        if not par:
            return None
        cap = self._cap
        if getattr(self, "_par_cap", 0) != cap:
            self._flags = np.zeros(2 * cap, dtype=np.int32)
            self._abuf = np.zeros((NCHUNK, cap))
            self._pbuf = np.zeros((NCHUNK, cap))
            self._fbuf = np.zeros((NCHUNK, cap, 2))
            self._par_cap = cap
        return (self._flags, self._abuf, self._pbuf, self._fbuf)

    def _growth_buffers(self, g):
        """run_steps' ``growth`` (dynamics.GROWTH_FIELDS): None without growth (its kernels are then not compiled)."""
        cap = self._cap
        if g is None:
            return None
        if getattr(self, "_gcap", 0) != cap:
            ecap = cap // 8 + 16
            self._rb = np.zeros(cap)
            self._rd = np.zeros(cap)
            self._vrb = np.zeros(cap + ecap)
            self._vrd = np.zeros(cap + ecap)
            self._ev_kind = np.zeros(ecap, dtype=np.int32)
            self._ev_cell = np.zeros(ecap, dtype=np.int32)
            self._dead = np.zeros(ecap, dtype=np.int32)
            self._gcap = cap
        return (LAWS[g.law], g.P_h, SAMPLERS[g.sampler], g.division_distance, MIN_CELLS, g.max_cells, self._rb,
                self._rd, self._vrb, self._vrd, self._ev_kind, self._ev_cell, self._dead, self._ringbuf,
                g.mutation_table(len(self._types)))

    def _advance(self, total, dt):
        n = self._n
        nth = self._thread_count()
        par = nth > 1
        bufs = self._buffers(par)
        if par:
            numba.set_num_threads(nth)
        snap = self._snapshot()
        tab = self._table
        use_perim = bool((tab[:, COL["gamma"]] != 0).any())
        use_motility = bool((tab[:, COL["v0"]] != 0).any())
        use_noise = use_motility and bool((tab[:, COL["Dr"]] != 0).any())
        done = 0
        rebuilds = 0
        mech_rebuilds = 0
        last_rebuild = -1
        self._geom_ok = False
        g = self.growth
        ev = self._growth_buffers(g)
        try:
            while done < total:
                if g is not None and self._n + self._n // 8 + 16 > self._cap:
                    self._alloc(int(self._cap * 1.5) + 64)
                    bufs = self._buffers(par)
                    ev = self._growth_buffers(g)
                n = self._n
                spacing = math.sqrt(self._Lx * self._Ly / n)
                self._counts[:] = 0
                # return to Python often (Ctrl-C): CHUNK_CELL_STEPS cell-steps, or CHUNK_SECONDS at the step cost
                # last measured (rescued steps cost up to ~20,000 substeps each; a fresh tissue starts with 16
                # steps); any split is bitwise neutral
                est = getattr(self, "_sec_per_step", None)  # measured on this tissue's last chunk
                cap = 16 if est is None else max(1, int(CHUNK_SECONDS / max(est, 1e-9)))
                chunk = min(total - done, max(1, CHUNK_CELL_STEPS // n), cap)
                t_chunk = time.perf_counter()
                s, st, cell, n_new = run_steps(chunk, dt, self._mu, np.uint64(self._key), self._step, self._pos,
                                        self._pol, self._ctype, self._table, self._tri, self._off, self._adj, self._cc,
                                        n, self._Lx, self._Ly, self._dvec, self._evec, self._il, self._area,
                                        self._perim, self._ka, self._gp, self._force, self._stack, self._touched,
                                        self._counts, self._shift, self._pos_prev, self._pos_euler, use_perim,
                                        use_motility, use_noise, MAX_DISP * spacing, 10 * n + 1000, bufs, ev,
                                        self.adaptive)
                t_chunk = time.perf_counter() - t_chunk
                self._kernel_s += t_chunk
                if s > 0:
                    self._sec_per_step = t_chunk / s
                self._n = n_new
                self._stats["flips"] += int(self._counts[0])
                self._stats["refined_steps"] += int(self._counts[3])
                self._stats["births"] = self._stats.get("births", 0) + int(self._counts[4])
                self._stats["deaths"] = self._stats.get("deaths", 0) + int(self._counts[5])
                self._stats["mutations"] = self._stats.get("mutations", 0) + int(self._counts[8])
                if self._counts[6]:
                    self._stats["adaptive_steps"] = self._stats.get("adaptive_steps", 0) + int(self._counts[6])
                    self._stats["adaptive_substeps"] = (self._stats.get("adaptive_substeps", 0)
                                                        + int(self._counts[7]))
                done += s
                self._step += s
                self._stats["steps"] += s
                if st == tg.OK:
                    continue
                if st == NEED_GROW:
                    continue
                if st in (TOO_MANY, TOO_FEW, TOO_MANY_EVENTS):
                    self._geom_ok = False
                    what = {TOO_MANY: f"the tissue grew to {self._n} cells, above max_cells = {g.max_cells}",
                            TOO_FEW: f"a death would take the tissue ({self._n} cells) below the minimum {MIN_CELLS}",
                            TOO_MANY_EVENTS: f"{cell} birth/death events in one step: rate * dt is far from small"}[st]
                    raise SimulationError(f"step {done} of this call: {what}; the tissue is kept as it is after that "
                                          f"step (save it with .save())", step=done, bound=what,
                                          kind={TOO_MANY: "too_many", TOO_FEW: "too_few", TOO_MANY_EVENTS: "events"}[st])
                if st == tg.NEED_REBUILD:
                    if s == 0 and rebuilds and last_rebuild == done:
                        self._restore(snap)
                        raise SimulationError(f"step {done} of this call: the triangulation is invalid right after a "
                                              f"global rebuild", step=done, bound="valid Delaunay after rebuild",
                                              kind="rebuild")
                    rebuilds += 1
                    last_rebuild = done
                    reason = tg.REASONS.get(int(self._counts[2]), "unknown")
                    if not 10 <= int(self._counts[2]) <= 13:  # a division/death's local update is not the geometry's fault
                        mech_rebuilds += 1
                    if mech_rebuilds > REBUILD_STORM and mech_rebuilds * 2 > done:
                        self._restore(snap)
                        raise SimulationError(
                            f"step {done} of this call: rebuild storm, {mech_rebuilds} global rebuilds in {done} steps (last: "
                            f"'{reason}'): the geometry is degenerate (cells near slivers or near-coincident: e.g. p0 >= 5, "
                            f"or births and deaths far faster than mechanical relaxation), so local updates cannot keep "
                            f"up; the tissue is as it was before this call", step=done, bound=f"<= {REBUILD_STORM} rebuilds, or 1 per 2 steps",
                            kind="rebuild")
                    try:
                        self._rebuild(reason)
                    except (ValueError, SimulationError) as exc:
                        self._restore(snap)
                        raise SimulationError(f"step {done} of this call: global rebuild after '{reason}' failed: {exc}",
                                              step=done, bound="valid periodic triangulation", kind="rebuild") from None
                    continue
                if st == BLOWUP:
                    pos = self._pos[cell].copy()
                    self._restore(snap)
                    raise SimulationError(
                        f"step {done} of this call: cell {cell} at {pos.tolist()} moved more than "
                        f"{MAX_DISP:g} mean spacings in one step (or to a non-finite position); "
                        f"lower dt (stability bound {self.max_stable_dt():.4g}) or the activity v0",
                        step=done, cell=int(cell), bound=f"|dr| <= {MAX_DISP:g} * spacing per step", kind="blowup")
        except KeyboardInterrupt:  # Ctrl-C between two compiled chunks: undo the call, as for an error
            self._restore(snap)
            raise
        self._geom_ok = False

    # ---------------------------------------------------- local insert/remove
    def add_cell(self, near: int, offset: ArrayLike, cell_type: int | None = None, angle: float = 0.0) -> int:
        """Insert a cell at ``positions[near] + offset`` (local update of the
        triangulation).  Returns the new cell's index (``n - 1`` after)."""
        self._geometry()
        off = np.asarray(offset, dtype=np.float64)
        if off.shape != (2,) or not np.all(np.isfinite(off)):
            raise ValueError(f"offset = {offset!r} must be two finite numbers")
        near = int(near)
        if not 0 <= near < self._n:
            raise ValueError(f"near = {near} is out of range; allowed: 0..{self._n - 1}")
        ct = int(self._ctype[near] if cell_type is None else cell_type)
        if not 0 <= ct < len(self._types):
            raise ValueError(f"cell_type = {cell_type} is out of range; allowed: 0..{len(self._types) - 1}")
        spacing = math.sqrt(self._Lx * self._Ly / self._n)
        d = self._pos[: self._n] - (self._pos[near] + off)
        d[:, 0] -= self._Lx * np.round(d[:, 0] / self._Lx)
        d[:, 1] -= self._Ly * np.round(d[:, 1] / self._Ly)
        j = int(np.argmin(np.hypot(d[:, 0], d[:, 1])))
        if math.hypot(*d[j]) < MIN_SEPARATION * spacing:
            raise ValueError(f"the new cell would be {math.hypot(*d[j]):.3g} from cell {j}; allowed: separation >= "
                             f"{MIN_SEPARATION:g} x mean spacing = {MIN_SEPARATION * spacing:.3g}")
        if self._n + 1 > self._cap:
            self._alloc(max(self._n + 1, int(self._cap * 1.5) + 8))
        n = self._n
        self._counts[:] = 0
        st = tg.insert(self._pos, self._tri, self._off, self._adj, self._cc, n, self._Lx, self._Ly, near,
                       off[0], off[1], self._stack, self._touched, self._counts, 10 * n + 1000)
        self._stats["flips"] += int(self._counts[0])
        self._pol[n] = (math.cos(float(angle)), math.sin(float(angle)))
        self._ctype[n] = ct
        self._n = n + 1
        if st != tg.OK:
            self._pos[n] = self._pos[near] + off
            self._rebuild("insert")
        self._geom_ok = False
        return n

    def remove_cell(self, i: int) -> None:
        """Remove cell ``i``; the last cell takes index ``i``.  Local update."""
        self._geometry()
        i = int(i)
        n = self._n
        if not 0 <= i < n:
            raise ValueError(f"cell index {i} is out of range; allowed: 0..{n - 1}")
        if n - 1 < MIN_CELLS:
            raise ValueError(f"removing a cell would leave {n - 1} < {MIN_CELLS} cells")
        self._counts[:] = 0
        st = tg.remove(self._pos, self._tri, self._off, self._adj, self._cc, n, self._Lx, self._Ly, i,
                       self._stack, self._touched, self._counts, 10 * n + 1000, self._ringbuf)
        self._stats["flips"] += int(self._counts[0])
        self._pol[i] = self._pol[n - 1]
        self._ctype[i] = self._ctype[n - 1]
        if st != tg.OK:
            self._pos[i] = self._pos[n - 1]
            self._n = n - 1
            self._rebuild("remove")
        else:
            self._n = n - 1
        self._geom_ok = False

    # -------------------------------------------------------------- save/load
    def copy(self) -> Tissue:
        t = Tissue._from_state(self._state())
        t.threads = self.threads
        t.adaptive = self.adaptive
        return t

    def reseed(self, seed, angles: ArrayLike | None = None) -> Tissue:
        """Give this tissue the noise stream of ``seed`` (as a tissue built
        with that seed gets) and, if given, new polarity angles (n finite
        numbers); the step counter restarts at 0.  With :meth:`copy`, a way to
        start many episodes from one relaxed tissue without rebuilding its
        triangulation."""
        if angles is not None:
            ang = _real_array("angles", angles)
            if ang.shape != (self._n,) or not np.all(np.isfinite(ang)):
                raise ValueError(f"angles must be {self._n} finite numbers; got shape {ang.shape}")
            self._pol[: self._n, 0] = np.cos(ang)
            self._pol[: self._n, 1] = np.sin(ang)
        self._key = key_from_seed(seed)
        self._step = 0
        return self

    def _state(self):
        n = self._n
        meta = {"box": [self._Lx, self._Ly], "mu": self._mu, "key": str(self._key), "step": self._step,
                "types": [{f: getattr(t, f) for f in FIELDS} for t in self._types],
                "stats": self._stats, "version": 1,
                "growth": None if self.growth is None else dataclasses.asdict(self.growth)}
        arrays = {"pos": self._pos[:n].copy(), "pol": self._pol[:n].copy(), "ctype": self._ctype[:n].copy(),
                  "tri": self._tri[: 2 * n].copy(), "off": self._off[: 2 * n].copy(),
                  "adj": self._adj[: 2 * n].copy(), "cc": self._cc[:n].copy()}
        return meta, arrays

    @classmethod
    def _from_state(cls, state):
        meta, a = state
        types = [CellType(**t) for t in meta["types"]]
        t = cls.__new__(cls)
        t._Lx, t._Ly = meta["box"]
        t._types = tuple(types)
        t._table = pack_types(types)
        t._mu = float(meta["mu"])
        t._key = int(meta["key"])
        t._step = int(meta["step"])
        n = len(a["pos"])
        t._n = n
        t._alloc(n)
        t._pos[:n] = a["pos"]
        t._pol[:n] = a["pol"]
        t._ctype[:n] = a["ctype"]
        t._tri[: 2 * n] = a["tri"]
        t._off[: 2 * n] = a["off"]
        t._adj[: 2 * n] = a["adj"]
        t._cc[:n] = a["cc"]
        st = dict(meta["stats"])
        st["rebuild_reasons"] = [tuple(r) for r in st["rebuild_reasons"]]
        t._stats = st
        t._geom_ok = False
        t._kernel_s = 0.0
        if meta.get("growth") is not None:
            t._growth = Growth(**meta["growth"])
        return t

    def save(self, path: str | os.PathLike) -> None:
        """Write the whole state (positions, angles, triangulation, RNG counter) to ``path`` (.npz)."""
        meta, arrays = self._state()
        with open(path, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Tissue:
        """A tissue saved by :meth:`save`.  Every field is validated first (:mod:`.savefile`: shapes, dtypes,
        index ranges, a consistent torus triangulation, parameters, version); a bad or foreign file raises
        ``ValueError`` naming the field, and no kernel ever sees its arrays."""
        from .savefile import ARRAYS, check_state

        with open(path, "rb") as fh:  # a missing file stays FileNotFoundError
            try:
                z = np.load(fh, allow_pickle=False)
                if not isinstance(z, np.lib.npyio.NpzFile):
                    raise ValueError("a single array, not an .npz archive")
                with z:
                    if "meta" not in z.files:
                        raise ValueError("no 'meta' entry")
                    raw = z["meta"]
                    if raw.dtype.kind != "U" or raw.shape != ():
                        raise ValueError(f"'meta' is {raw.dtype} of shape {raw.shape}, not one JSON string")
                    meta = json.loads(str(raw))
                    arrays = {k: z[k] for k in ARRAYS if k in z.files}
            except Exception as e:  # noqa: BLE001  any failure to parse a foreign archive: zipfile, zlib, numpy, json
                raise ValueError(f"{os.fspath(path)!s} is not a readable tissue save file: {e}") from None
        try:
            arrays, types, growth = check_state(meta, arrays, MIN_CELLS)
            if growth is not None:
                growth.mutation_table(len(types))   # its mutation rules name types of this tissue
        except ValueError as e:
            raise ValueError(f"{os.fspath(path)!s}: {e}") from None
        meta = dict(meta, types=[t.as_dict() for t in types])
        meta["stats"] = dict({k: 0 for k in ("flips", "rebuilds", "steps", "refined_steps", "births", "deaths")},
                             **meta["stats"])
        meta["stats"].setdefault("rebuild_reasons", [])
        t = cls._from_state((meta, arrays))
        t._growth = growth
        return t

    def __repr__(self):
        return f"Tissue(n={self._n}, box=({self._Lx:g}, {self._Ly:g}), types={len(self._types)}, step={self._step})"
