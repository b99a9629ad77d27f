"""Mechanically coupled birth and death and their event samplers.

The rate laws are those of L. Brézin and K. S. Korolev, "Mechanically-driven
growth and competition in a Voronoi model of tissues", arXiv:2405.07899
(2024): birth and death rates coupled to the cell's area and perimeter (the
general law) or to its pressure.

Rates per cell, with the type's ``r0, lam, beta``:

``x = a - a0 + beta (p - p0)``   (law "area"; beta = 0 is pure area coupling)
``x = P_h - P``                  (law "pressure"; P = -K (a - a0) - gamma p (p - p0) / (2 a))
``rb = r0 + lam max(0, x)``,  ``rd = r0 - lam min(0, x)``  (so rb - rd = lam x).

Sign of the pressure law: the paper writes ``max(0, P - P_h)`` for births,
but also says the law is the general one with ``beta = gamma p0 / (2 a0)``.
Linearising, ``P - P_h = -[(a - a0) + beta (p - p0)] + const``, so only
``x = P_h - P`` is that law; the literal sign makes compressed cells divide
and stretched ones die, a positive feedback with no stable cell number.
Cells below the homeostatic pressure grow, as in Basan et al. (2009); with
this sign and P_h from :func:`homeostatic_pressure`, N stays at N0
(tests/test_growth.py, python -m studies.paper.fig2_growth).

``lam = 0`` leaves pure demographic noise at rate r0.  Rates are frozen over
one mechanics step and computed from the areas and perimeters at the start of
that step.  Two samplers, both driven by the counter-based RNG:

``"bernoulli"``  each cell has one event with probability 1 - exp(-(rb+rd) dt),
                 a birth with probability rb / (rb + rd).  Cost O(N) per step.
``"exact"``      the continuous-time branching process with frozen rates over
                 [0, dt] (Gillespie): daughters born inside the step inherit
                 their mother's rates and may themselves divide or die before
                 the step ends.  Cost O(N) per step plus O(N) per event.
                 The two agree to O(rate dt); they differ when rate dt is not
                 small (Bernoulli allows one event per cell and step).

Division (paper Fig. 1b): a line through the centre at a uniform random
angle; the two daughters sit at ``+- d/2`` along its normal, with
``d/2 = min(division_distance/2 * sqrt(a_mother), 0.45 * nearest-neighbour
distance)`` (default division_distance 0.4).  The second bound keeps both
daughters inside the disk inscribed in the mother's Voronoi cell, so always
inside the mother cell; the first keeps them apart enough that the new
Voronoi edge between them is not singular (forces grow like 1/separation:
d = 0.1 blew up at dt = 0.01).  Both inherit the type, the daughter gets a
fresh polarity.
Death removes the centre.  Both update the kept triangulation locally.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tissue_env._checks import invalid

from ._jit import njit
from .codes import C_BIRTHS, C_DEATHS, C_MUTATIONS, NEED_GROW, OK, TOO_FEW  # noqa: F401
from .edits import insert, remove
from .params import COL
from .rng import hash3

if TYPE_CHECKING:
    from .tissue import Tissue

LAWS = {"area": 0, "pressure": 1}
SAMPLERS = {"bernoulli": 0, "exact": 1}
_GROWTH_STREAM = np.uint64(0x6A09E667F3BCC909)
_MUTATION_STREAM = np.uint64(0xBB67AE8584CAA73B)
_K, _A0, _G, _P0 = COL["K"], COL["a0"], COL["gamma"], COL["p0"]
_LAM, _R0, _BETA = COL["lam"], COL["r0"], COL["beta"]


@dataclass(frozen=True)
class Growth:
    """How cells divide and die (validated, frozen).

    law: "area" (x = a - a0 + beta (p - p0)) or "pressure" (x = P_h - P; see the module note on the sign).
    P_h: homeostatic pressure for the pressure law (see :func:`homeostatic_pressure`).
    sampler: "exact" or "bernoulli".
    division_distance: daughter separation in units of sqrt(mother's area), in (0, 0.8]
        (capped by 0.9 x the mother's nearest-neighbour distance).
    max_cells: a tissue growing past this stops with an error (state kept).
    mutation: ``((from_type, to_type, probability), ...)``: when a cell of
        ``from_type`` divides, its new daughter is of ``to_type`` with that
        probability (drawn from the tissue's counter-based RNG, so
        reproducible with the seed; e.g. drug resistance arising at
        division).  Empty (the default) costs nothing.  Type indices are
        checked against the tissue's types when the growth is set.

    :param law: "area" or "pressure".
    :param P_h: the pressure law's homeostatic pressure.
    :param sampler: "exact" or "bernoulli".
    :param division_distance: daughters' separation, in mean cell spacings.
    :param max_cells: the most cells the tissue may hold.
    :param mutation: ``(from type, to type, probability)`` triples for daughters.
    :raises ValueError: a field outside its range, naming it.
    """

    law: str = "area"
    P_h: float = 0.0
    sampler: str = "exact"
    division_distance: float = 0.4
    max_cells: int = 1_000_000
    mutation: tuple = ()

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise invalid("Growth.law", self.law, f"{sorted(LAWS)}")
        if self.sampler not in SAMPLERS:
            raise invalid("Growth.sampler", self.sampler, f"{sorted(SAMPLERS)}")
        if not (isinstance(self.P_h, (int, float)) and math.isfinite(self.P_h)):
            raise invalid("Growth.P_h", self.P_h, "a finite number")
        d = self.division_distance
        if not (isinstance(d, (int, float)) and 0.0 < d <= 0.8):
            raise invalid("Growth.division_distance", d, "(0, 0.8]")
        if isinstance(self.max_cells, bool) or not isinstance(self.max_cells, int) or self.max_cells < 16:
            raise invalid("Growth.max_cells", self.max_cells, "an integer >= 16")
        try:
            rules = tuple(tuple(r) for r in self.mutation)
        except TypeError:
            rules = None
        if rules is None or any(len(r) != 3 for r in rules):
            raise invalid('Growth.mutation', self.mutation, 'a tuple of (from_type, to_type, probability) triples')
        seen = set()
        for i, (a, b, p) in enumerate(rules):
            for nm, v in (("from_type", a), ("to_type", b)):
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                    raise invalid(f"Growth.mutation[{i}].{nm}", v, "a type index >= 0")
            if a == b:
                raise ValueError(f"Growth.mutation[{i}]: from_type = to_type = {a}; allowed: two different types")
            if a in seen:
                raise ValueError(f"Growth.mutation[{i}]: from_type {a} has a rule already; allowed: one per type")
            seen.add(a)
            if isinstance(p, bool) or not isinstance(p, (int, float)) or not (0.0 <= p <= 1.0):
                raise invalid(f"Growth.mutation[{i}].probability", p, "a number in [0, 1]")
        object.__setattr__(self, "mutation", tuple((int(a), int(b), float(p)) for a, b, p in rules))

    def mutation_table(self, n_types: int) -> np.ndarray:
        """The kernels' form of :attr:`mutation`: one row per type, (target type or -1, probability).

        :param n_types: the tissue's number of cell types.
        :returns: an (n_types, 2) float array.
        """
        tab = np.zeros((n_types, 2))
        tab[:, 0] = -1.0
        for a, b, p in self.mutation:
            if a >= n_types or b >= n_types:
                raise ValueError(f"Growth.mutation = {self.mutation!r} names type {max(a, b)}; allowed: types "
                                 f"0..{n_types - 1} of this tissue")
            tab[a] = (b, p)
        return tab


@njit(error_model="numpy", nogil=True)
def rates(n, ctype, table, area, perim, law, P_h, rb, rd):
    """Birth and death rates of every cell; returns their total."""
    tot = 0.0
    for v in range(n):
        ty = ctype[v]
        lam = table[ty, _LAM]
        r0 = table[ty, _R0]
        if lam == 0.0:
            rb[v] = r0
            rd[v] = r0
        else:
            a = area[v]
            p = perim[v]
            if law == 0:
                x = a - table[ty, _A0] + table[ty, _BETA] * (p - table[ty, _P0])
            else:
                x = P_h - (-table[ty, _K] * (a - table[ty, _A0])
                           - table[ty, _G] * p * (p - table[ty, _P0]) / (2.0 * a))
            if x > 0.0:
                rb[v] = r0 + lam * x
                rd[v] = r0
            else:
                rb[v] = r0
                rd[v] = r0 - lam * x
        tot += rb[v] + rd[v]
    return tot


@njit(inline="always", error_model="numpy")
def _u2(key, step, index):
    h = hash3(key ^ _GROWTH_STREAM, step, index)
    return (float(h >> np.uint64(32)) + 0.5) * (1.0 / 4294967296.0), float(h & np.uint64(0xFFFFFFFF)) * (
        1.0 / 4294967296.0)


@njit(error_model="numpy", nogil=True)
def sample_bernoulli(n, rb, rd, dt, key, gstep, ev_kind, ev_cell):
    """Events as (kind, cell), kind 1 birth / -1 death; returns their number."""
    m = 0
    for v in range(n):
        r = rb[v] + rd[v]
        if r > 0.0:
            u1, u2 = _u2(key, gstep, v)
            if u1 < -math.expm1(-r * dt):
                if m < ev_kind.shape[0]:
                    ev_kind[m] = 1 if u2 * r < rb[v] else -1
                    ev_cell[m] = v
                m += 1
    return m


@njit(error_model="numpy", nogil=True)
def sample_exact(n, rb, rd, dt, key, gstep, ev_kind, ev_cell, vrb, vrd):
    """Gillespie over [0, dt] with frozen rates; daughters (virtual indices
    n, n+1, ...) inherit their mother's rates; the dead stop.  Returns the
    number of events (capped by the buffers: a return above the cap means
    the buffers were too small)."""
    tot = 0.0
    for v in range(n):
        vrb[v] = rb[v]
        vrd[v] = rd[v]
        tot += rb[v] + rd[v]
    cap = min(ev_kind.shape[0], vrb.shape[0] - n)
    m = 0
    t = 0.0
    nv = n
    k = 0
    while tot > 0.0:
        u1, u2 = _u2(key, gstep, 2 * k)
        k += 1
        t += -math.log(u1) / tot
        if t > dt:
            break
        if m >= cap:
            return cap + 1
        target = u2 * tot
        acc = 0.0
        chosen = nv - 1
        kind = 1
        for v in range(nv):
            acc += vrb[v]
            if target < acc:
                chosen = v
                kind = 1
                break
            acc += vrd[v]
            if target < acc:
                chosen = v
                kind = -1
                break
        ev_kind[m] = kind
        ev_cell[m] = chosen
        m += 1
        if kind == 1:
            vrb[nv] = vrb[chosen]
            vrd[nv] = vrd[chosen]
            tot += vrb[nv] + vrd[nv]
            nv += 1
        else:
            tot -= vrb[chosen] + vrd[chosen]
            vrb[chosen] = 0.0
            vrd[chosen] = 0.0
        if tot < 1e-300:
            break
    return m


@njit(error_model="numpy", nogil=True)
def _nearest(i, pos, tri, off, adj, cc, Lx, Ly):
    """Distance from cell i to its nearest Delaunay neighbour (from positions)."""
    c0 = cc[i]
    t = c0 // 3
    k = c0 % 3
    best = np.inf
    for _ in range(64):
        k1 = (k + 1) % 3
        j = tri[t, k1]
        dx = pos[j, 0] + off[t, k1, 0] * Lx - pos[i, 0] - off[t, k, 0] * Lx
        dy = pos[j, 1] + off[t, k1, 1] * Ly - pos[i, 1] - off[t, k, 1] * Ly
        best = min(best, math.sqrt(dx * dx + dy * dy))
        a = adj[t, k1]
        t = a // 3
        k = (a % 3 + 1) % 3
        if 3 * t + k == c0:
            break
    return best


@njit(inline="always", error_model="numpy")
def _division_offset(i, n0, u1, geom, state, Lx, Ly, div_dist):
    """The half-offset between the two daughters of cell ``i``: at angle ``2 pi u1``, of length
    ``div_dist / 2`` times the square root of the mother's area, at most 0.45 of her nearest neighbour's
    distance.

    :param i: the mother.
    :param n0: the cells at the step's start (a higher index: a daughter born earlier in this step, which has
        about half its mother's area).
    :param u1: the event's first uniform number.
    :param geom: the GeometryRecord (areas at the step's start).
    :param state: the StateRecord.
    :param Lx: the box's width.
    :param Ly: its height.
    :param div_dist: the division distance.
    :returns: ``(nx, ny)``."""
    phi = 2.0 * math.pi * u1
    half = 0.5 * div_dist * math.sqrt(geom.area[i] if i < n0 else 0.5)
    half = min(half, 0.45 * _nearest(i, state.pos, state.tri, state.off, state.adj, state.cc, Lx, Ly))
    return math.cos(phi) * half, math.sin(phi) * half


@njit(inline="always", error_model="numpy")
def _place_daughters(state, work, n, Lx, Ly, i, nx, ny, max_flips):
    """Daughter 1 is inserted at ``+(nx, ny)``, the mother removed (daughter 1 takes her index), daughter 2
    inserted at ``-(nx, ny)`` (index ``n``): all local, and never three collinear centres (mother between
    her daughters) in one triangulation.

    :param state: the StateRecord.
    :param work: the ScratchRecord.
    :param n: the cells in use.
    :param Lx: the box's width.
    :param Ly: its height.
    :param i: the mother.
    :param nx: the half-offset's x.
    :param ny: its y.
    :param max_flips: the flip budget.
    :returns: OK, or the status of the local update that failed."""
    st = insert(state, work, n, Lx, Ly, i, nx, ny, max_flips)
    if st != OK:
        return st
    st = remove(state, work, n + 1, Lx, Ly, i, max_flips)
    if st != OK:
        return st
    return insert(state, work, n, Lx, Ly, i, -2.0 * nx, -2.0 * ny, max_flips)


@njit(inline="always", error_model="numpy")
def _daughter_states(e, i, n, u1, u2, state, counts, key, gstep, mut):
    """The daughters' types and polarities: the new one (index ``n``) takes the mother's type, or changes to
    ``mut[type, 0]`` with probability ``mut[type, 1]``; both get fresh polarity angles from ``u1``, ``u2``.

    :param e: the event's index.
    :param i: the mother's index (the first daughter's).
    :param n: the new daughter's.
    :param u1: the event's first uniform number.
    :param u2: its second.
    :param state: the StateRecord.
    :param counts: the counters (mutations counted).
    :param key: the noise stream's key.
    :param gstep: the step's counter.
    :param mut: the mutation table."""
    ctype, pol = state.ctype, state.pol
    two_pi = 2.0 * math.pi
    ty = ctype[i]
    ctype[n] = ty
    if mut[ty, 1] > 0.0:
        um, _ = _u2(key ^ _MUTATION_STREAM, gstep, e)
        if um < mut[ty, 1]:
            ctype[n] = int(mut[ty, 0])
            counts[C_MUTATIONS] += 1
    th = two_pi * u2
    pol[n, 0] = math.cos(th)
    pol[n, 1] = math.sin(th)
    th = two_pi * (u1 + u2 - math.floor(u1 + u2))
    pol[i, 0] = math.cos(th)
    pol[i, 1] = math.sin(th)


@njit(inline="always", error_model="numpy")
def _deaths(m, state, work, n, Lx, Ly, max_flips, ev_kind, ev_cell, dead, min_cells):
    """The deaths among the ``m`` events, in decreasing index order (swap-with-last keeps the others; a cell
    listed twice dies once).

    :param m: the events.
    :param state: the StateRecord.
    :param work: the ScratchRecord.
    :param n: the cells in use.
    :param Lx: the box's width.
    :param Ly: its height.
    :param max_flips: the flip budget.
    :param ev_kind: the events' kinds (-1: death).
    :param ev_cell: their cells.
    :param dead: a buffer for the dying cells.
    :param min_cells: the fewest cells allowed.
    :returns: ``(n, status)``: TOO_FEW (that death not applied) when one would leave fewer than ``min_cells``."""
    ctype, pol, counts = state.ctype, state.pol, work.counts
    nd = 0
    for e in range(m):
        if ev_kind[e] == -1:
            dead[nd] = ev_cell[e]
            nd += 1
    if nd:
        dsort = np.sort(dead[:nd])
        prev = -1
        for q in range(nd - 1, -1, -1):
            i = dsort[q]
            if i == prev:
                continue
            prev = i
            if n - 1 < min_cells:
                return n, TOO_FEW
            st = remove(state, work, n, Lx, Ly, i, max_flips)
            if st != OK:
                return n, st
            ctype[i] = ctype[n - 1]
            pol[i, 0] = pol[n - 1, 0]
            pol[i, 1] = pol[n - 1, 1]
            n -= 1
            counts[C_DEATHS] += 1
    return n, OK


@njit(error_model="numpy", nogil=True)
def apply_events(m, state, geom, work, n, Lx, Ly, key, gstep, max_flips, growth):
    """The ``m`` events of step ``gstep`` in ``growth``'s ``ev_kind``/``ev_cell``: divisions first (the new
    daughter takes index n, the other daughter keeps the mother's index; the new one changes type to
    ``mut[type, 0]`` with probability ``mut[type, 1]``, see :class:`Growth`), then deaths in decreasing index
    order (:func:`_deaths`).  A death that would leave fewer than ``min_cells`` is not applied (status
    TOO_FEW), so the triangulation stays valid.

    :param m: the events.
    :param state: the StateRecord of state.py.
    :param geom: the GeometryRecord.
    :param work: the ScratchRecord.
    :param n: the cells in use.
    :param Lx: the box's width.
    :param Ly: its height.
    :param key: the noise stream's key.
    :param gstep: the step's counter.
    :param max_flips: the flip budget.
    :param growth: the step loop's growth tuple (dynamics.GROWTH_FIELDS).
    :returns: ``(new n, status)``."""
    (_law, _P_h, _sampler, div_dist, min_cells, _max_cells, _rb, _rd, _vrb, _vrd, ev_kind, ev_cell, dead,
     mut) = growth
    n0 = n
    for e in range(m):
        if ev_kind[e] == 1:
            i = ev_cell[e]
            u1, u2 = _u2(key, gstep, 1 << 40 | e)
            nx, ny = _division_offset(i, n0, u1, geom, state, Lx, Ly, div_dist)
            st = _place_daughters(state, work, n, Lx, Ly, i, nx, ny, max_flips)
            if st != OK:
                return n, st
            _daughter_states(e, i, n, u1, u2, state, work.counts, key, gstep, mut)
            n += 1
            work.counts[C_BIRTHS] += 1
    return _deaths(m, state, work, n, Lx, Ly, max_flips, ev_kind, ev_cell, dead, min_cells)


def homeostatic_pressure(tissue: Tissue, n_steps: int = 2000, dt: float = 0.01, every: int = 20,
                         substep: bool = True) -> float:
    """P_h for the pressure law: the time-averaged mean pressure of the
    tissue without growth at its current cell number.  Since rb - rd =
    lam (P_h - P) exactly, this P_h makes the mean growth rate vanish at that
    N, so the steady-state cell number is N0.

    :param tissue: the tissue (copied; it is not changed)
    :param n_steps: steps of ``dt`` measured over
    :param dt: the step
    :param every: the pressure is sampled every this many steps
    :param substep: a step above the step-size guard's bound is split into substeps (as the episodes' steps
        are), within ``tissue.MAX_SUBSTEPS`` per step; False refuses it (ValueError), as before: a stiff
        resident (gamma = 10 at dt = 0.01) made every reset of a pressure-law env fail.  Where no step needs
        splitting both give the same trajectory, bit for bit
    :returns: P_h
    :raises ValueError: ``dt`` above the guard's bound without ``substep``, or more substeps than the budget
    """
    t = tissue.copy()
    t.growth = None  # at fixed N
    ps = []
    for _ in range(n_steps // every):
        t.step(every, dt, substep=substep)
        ps.append(float(np.mean(t.pressures())))
    return float(np.mean(ps))
