"""Stability study: stiff and extreme cases, what holds and what is refused.

    python -m studies.numerics.stability [--size full|small] [--cases NAME ...] [--soak-steps 1000000]

Each case is run three ways from the same start: at the default dt = 0.01
with the step-size guard as it is (``step(n, 0.01)``), at the guard's own
dt (``step(n, max_stable_dt())``, same simulated time) and with substepping
(``step(n, 0.01, substep=True)``).  Verdicts:

- ``holds``: no error; every position finite; the triangulation valid
  (2n triangles, 3n edges, the same edges as a fresh Delaunay build of the
  final positions, up to cocircular ties); the cell areas sum to the box
  area to 1e-9 relative;
- ``refused: ...``: a ``ValueError`` before anything changed (the message's
  start is shown);
- ``stops: <kind>``: a :class:`SimulationError` naming what broke
  (collapse, max_cells, ...), the state kept valid;
- ``fails``: anything else (NaN, an invalid triangulation, another
  exception).  A failure is a bug, not a row to keep.

``small`` is the CI size (tests/test_stability.py asserts every row's
verdicts); ``full`` the documented one (results/stability.md).
"""
from __future__ import annotations

import math
import time
import warnings
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, Growth, SimulationError, Tissue
from tissue_env.sim import triangulation as tg

SCRIPT = "-m studies.numerics.stability"

DT = 0.01
BASE = dict(a0=1.0, p0=3.8, K=1.0, gamma=1.0, v0=0.05, Dr=1.0)


def valid(t):
    """None if the tissue is healthy, else what is wrong."""
    pos = t.positions
    if not np.all(np.isfinite(pos)):
        return "non-finite positions"
    tri, off = t.triangles()
    n = t.n
    if len(tri) != 2 * n:
        return f"{len(tri)} triangles for {n} cells"
    e = tg.edge_set(tri, off, len(tri))
    if len(e) != 3 * n:
        return f"{len(e)} edges for {n} cells"
    a = t.areas()
    box = float(np.prod(t.box))
    if abs(a.sum() - box) > 1e-9 * box:
        return f"areas sum to {a.sum():.12g}, box {box:.12g}"
    ref = Tissue.from_positions(pos, t.box, t.cell_types, t.types)
    ra = ref.areas()
    if np.max(np.abs(ra - a)) > 1e-9:  # same Voronoi cells as a fresh build (ties give equal areas)
        return f"kept triangulation differs from a fresh build (area diff {np.max(np.abs(ra - a)):.2e})"
    return None


def attempt(make, mode, n_steps):
    t = make()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # RateWarning is part of what some cases probe; its text is in the table
        try:
            if mode == "default":
                t.step(n_steps, DT)
            elif mode == "guard":
                dtg = min(DT, t.max_stable_dt())
                k = int(math.ceil(n_steps * DT / dtg))
                t.step(k, n_steps * DT / k)
            else:
                t.step(n_steps, DT, substep=True)
        except ValueError as e:
            return "refused: " + str(e)[:70], t
        except SimulationError as e:
            bad = valid(t)
            return (f"stops: {e.kind}" if bad is None else f"fails: {e.kind} then {bad}"), t
        except Exception as e:  # noqa: BLE001 - anything else is a failure to report
            return f"fails: {type(e).__name__}: {str(e)[:60]}", t
    bad = valid(t)
    return ("holds" if bad is None else f"fails: {bad}"), t


def random_tissue(n, seed=0, mutant=None, fractions=None, growth=None, **res):
    r = CellType(**{**BASE, **res})
    types = [r] if mutant is None else [r, CellType(**{**BASE, **mutant})]
    t = Tissue.random(n, types=types, fractions=fractions if mutant is not None else None, seed=seed)
    t.growth = growth
    return t


def near_pair(n, eps):
    t = random_tissue(n)
    xy = t.positions
    xy[1] = xy[0] + [eps, 0.0]
    return Tissue.from_positions(xy, t.box, t.cell_types, t.types)


def two_dividing(n):
    # two neighbouring cells of a type that divides at once (rate * dt = 2): both split in the same step
    t = random_tissue(n, mutant=dict(lam=0.0, r0=100.0), fractions=[1.0 - 2.0 / n, 2.0 / n], growth=None)
    ct = np.zeros(n, int)
    pos = t.positions
    i = 0
    j = int(np.argsort(np.hypot(*(pos - pos[i]).T))[1])
    ct[[i, j]] = 1
    t.cell_types = ct
    res, mut = t.types
    t.types = (res.replace(lam=0.0, r0=0.0), mut)
    t.growth = Growth(sampler="bernoulli", max_cells=4 * n)
    return t


def cases(size):
    small = size == "small"
    n = 64 if small else 400
    steps = 300 if small else 3000
    g = Growth(max_cells=4 * n)
    c = {}
    for K in (10, 100, 1000):
        c[f"K = {K}"] = (lambda K=K: random_tissue(n, K=K), steps)
    for G in (10, 100, 1000):
        c[f"gamma = {G}"] = (lambda G=G: random_tissue(n, gamma=G), steps)
    c["stiff mutant K = 100 in K = 1"] = (lambda: random_tissue(n, mutant=dict(K=100.0), fractions=[0.8, 0.2]), steps)
    c["stiff mutant gamma = 100 in gamma = 1"] = (lambda: random_tissue(n, mutant=dict(gamma=100.0),
                                                                        fractions=[0.8, 0.2]), steps)
    for p0 in (2.5, 3.0, 5.0, 6.0):
        c[f"p0 = {p0}"] = (lambda p0=p0: random_tissue(n, p0=p0), steps)
    for a0 in (0.2, 5.0):
        c[f"a0 = {a0}"] = (lambda a0=a0: random_tissue(n, a0=a0), steps)
    for v0 in (0.5, 1.0, 2.0):
        c[f"v0 = {v0}"] = (lambda v0=v0: random_tissue(n, v0=v0), steps)
    for Dr in (1e-3, 1e3):
        c[f"Dr = {Dr:g}"] = (lambda Dr=Dr: random_tissue(n, Dr=Dr), steps)
    c["fewest cells (8)"] = (lambda: random_tissue(8), steps)
    big = 16384 if small else 100_000
    c["many cells (16384 at CI size, 100000 full)"] = (lambda: random_tissue(big), 20 if small else 200)
    c["square lattice, p0 = 4"] = (lambda: Tissue.from_positions(
        np.stack(np.meshgrid(np.arange(8) + 0.5, np.arange(8) + 0.5), -1).reshape(-1, 2), 8.0, None,
        [CellType(**{**BASE, "p0": 4.0, "v0": 0.0})]), steps)
    c["square lattice, p0 = 3.8, active"] = (lambda: Tissue.from_positions(
        np.stack(np.meshgrid(np.arange(8) + 0.5, np.arange(8) + 0.5), -1).reshape(-1, 2), 8.0, None,
        [CellType(**BASE)]), steps)
    c["hexagonal lattice"] = (lambda: Tissue.hexagonal(8, 8, types=[CellType(**BASE)]), steps)
    c["two cells 1e-12 apart"] = (lambda: near_pair(n, 1e-12), steps)
    c["two cells 1e-6 apart"] = (lambda: near_pair(n, 1e-6), steps)
    c["two cells 1e-4 apart"] = (lambda: near_pair(n, 1e-4), steps)
    c["two neighbours dividing in one step"] = (lambda: two_dividing(n), 3)
    for lam in (10.0, 100.0):
        c[f"growth lam = {lam:g}"] = (lambda lam=lam: random_tissue(n, a0=0.9, lam=lam, growth=g), steps)
    c["growth r0 = 50 (rate * dt = 1)"] = (lambda: random_tissue(n, lam=0.0, r0=50.0, growth=g), 50)
    c["runaway: lam = 0, r0 = 1"] = (lambda: random_tissue(n, lam=0.0, r0=1.0, growth=Growth(max_cells=n + 8)),
                                       steps * 10)
    c["collapse: a0 = n / 5"] = (lambda: random_tissue(n, a0=n / 5.0, lam=0.5, growth=g), steps * 10)
    return c


# what each row must give (default dt / guard's dt / substep): asserted by tests/test_stability.py at size "small"
EXPECTED = {
    "K = 10": ("holds", "holds", "holds"),
    "K = 100": ("refused", "holds", "holds"),
    "K = 1000": ("refused", "holds", "holds"),
    "gamma = 10": ("refused", "holds", "holds"),
    "gamma = 100": ("refused", "holds", "holds"),
    "gamma = 1000": ("refused", "holds", "holds"),
    "stiff mutant K = 100 in K = 1": ("holds", "holds", "holds"),  # a stiff minority: Hessian lambda_max 122
    "stiff mutant gamma = 100 in gamma = 1": ("refused", "holds", "holds"),
    "p0 = 2.5": ("holds", "holds", "holds"),
    "p0 = 3.0": ("holds", "holds", "holds"),
    "p0 = 5.0": ("holds", "holds", "holds"),
    "p0 = 6.0": ("holds", "holds", "holds"),  # slivers: stopped with a rebuild storm until the adaptive steps
    "a0 = 0.2": ("holds", "holds", "holds"),
    "a0 = 5.0": ("holds", "holds", "holds"),
    "v0 = 0.5": ("holds", "holds", "holds"),
    "v0 = 1.0": ("holds", "holds", "holds"),
    "v0 = 2.0": ("holds", "holds", "holds"),
    "Dr = 0.001": ("holds", "holds", "holds"),
    "Dr = 1000": ("holds", "holds", "holds"),
    "fewest cells (8)": ("holds", "holds", "holds"),
    "many cells (16384 at CI size, 100000 full)": ("holds", "holds", "holds"),
    "square lattice, p0 = 4": ("holds", "holds", "holds"),
    "square lattice, p0 = 3.8, active": ("holds", "holds", "holds"),
    "hexagonal lattice": ("holds", "holds", "holds"),
    "two cells 1e-12 apart": ("refused", "refused", "refused"),
    "two cells 1e-6 apart": ("refused", "refused", "refused"),  # below MIN_SEPARATION = 1e-5 spacings
    "two cells 1e-4 apart": ("holds", "holds", "holds"),
    "two neighbours dividing in one step": ("holds", "holds", "holds"),
    "growth lam = 10": ("holds", "holds", "holds"),
    "growth lam = 100": ("holds", "holds", "holds"),
    # events; events; substeps hold (a rebuild storm until the tracked repair, issue 24.1)
    "growth r0 = 50 (rate * dt = 1)": ("stops", "stops", "holds"),
    "runaway: lam = 0, r0 = 1": ("stops", "stops", "stops"),
    "collapse: a0 = n / 5": ("stops", "stops", "stops"),
}


def run(name, make, n_steps):
    row = {"case": name}
    c0 = time.perf_counter()
    for mode in ("default", "guard", "substep"):
        try:
            v, t = attempt(make, mode, n_steps)
            st = t.stats
            row[mode] = v
            row[mode + "_info"] = f"n={t.n}, rebuilds={st['rebuilds']}, refined={st['refined_steps']}"
        except ValueError as e:  # the case could not even be built
            row[mode] = "refused: " + str(e)[:70]
            row[mode + "_info"] = "at construction"
    row["wall_s"] = time.perf_counter() - c0
    return row


def soak(n0=256, steps=1_000_000, block=10_000):
    """Long run with area-coupled growth: rebuilds, NaN, drift of the summed areas."""
    t = random_tissue(n0, a0=1.0, growth=Growth(max_cells=4 * n0))
    box = float(np.prod(t.box))
    worst, ns = 0.0, []
    c0 = time.perf_counter()
    for _ in report.progress(range(steps // block), "soak", unit="block"):
        t.step(block, DT)
        a = t.areas()
        worst = max(worst, abs(a.sum() - box) / box)
        ns.append(t.n)
    st = t.stats
    return {"steps": steps, "n0": n0, "max_rel_area_error": worst, "rebuilds": st["rebuilds"],
            "refined": st["refined_steps"], "births": st["births"], "deaths": st["deaths"], "n_min": min(ns),
            "n_max": max(ns), "finite": bool(np.all(np.isfinite(t.positions))), "valid": valid(t) is None,
            "wall_s": time.perf_counter() - c0}


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--size", choices=["small", "full"], default="full")
    ap.add_argument("--cases", nargs="*", default=None)
    ap.add_argument("--soak-steps", type=int, default=1_000_000)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    allc = cases(args.size)
    names = args.cases or list(allc)
    rows = []
    for nm in report.progress(names, "cases", unit="case"):
        make, k = allc[nm]
        rows.append(run(nm, make, k))
        r = rows[-1]
        report.say(f"{nm:40s} | {r['default'][:40]:40s} | {r['guard'][:40]:40s} | {r['substep'][:40]:40s} | "
                   f"{r['wall_s']:.1f} s")
    sk = soak(steps=args.soak_steps) if args.cases is None else None
    lines = report.header("Stability: what holds and what is refused", args.command,
                          f"Size {args.size} (N = {64 if args.size == 'small' else 400} unless the case says, "
                          f"v0 = 0.05, Dr = 1, p0 = 3.8 unless changed); three runs per case from the same start: "
                          f"dt = 0.01 as is, the guard's dt (max_stable_dt) for the same time, dt = 0.01 with "
                          f"substep=True.")
    lines += ["| case | dt = 0.01 | guard's dt | substep=True | details (substep run) |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['default']} | {r['guard']} | {r['substep']} | {r['substep_info']} |")
    if sk:
        lines += ["", f"Long soak: {sk['steps']} steps with area-coupled growth at N0 = {sk['n0']}: N in "
                  f"[{sk['n_min']}, {sk['n_max']}], {sk['births']} births, {sk['deaths']} deaths, {sk['rebuilds']} "
                  f"global rebuilds, {sk['refined']} refined steps, positions finite: {sk['finite']}, triangulation "
                  f"valid: {sk['valid']}, max relative error of the summed areas vs the box area "
                  f"{sk['max_rel_area_error']:.1e}; {sk['wall_s']:.0f} s."]
    if args.cases is None:
        report.write(Path(args.out) / f"stability{'_small' if args.size == 'small' else ''}.md", lines)
    print("\n".join(lines))

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
