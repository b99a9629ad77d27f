"""Why the selection coefficient of a droplet invasion falls with the tissue size (issue 34, item 1).

    python -m studies.paper.size_scaling [--sizes 64,128,256,512,1024,2048,4096] [--reps 12] [--reps-big 8]
        [--fractions 0.025,0.05,0.1,0.2,0.4] [--f-n0 1024] [--time 100] [--workers 1]

Mutant a0 x 0.9 in the solid resident (p0 = 3.3), paper convention, area coupling, exact sampler, dt = 0.01,
every run to t = ``--time`` (or until the mutant is extinct or fixed).  Three experiments, one change at a time:

(a) the interface.  At every N of ``--sizes`` (f0 = 0.1): a central droplet (the Fig. 3 start), a
    scattered start (mutants drawn at random: every mutant touches residents), and a stripe (the mutants
    are the f0 N cells of smallest x: a band across the periodic box with two flat interfaces, so a
    boundary-to-bulk ratio that falls like 1/sqrt(N) as in the droplet, but no curvature).  At N = ``--f-n0``:
    the droplet at every f0 of ``--fractions`` (its boundary-to-bulk ratio goes as 1/sqrt(f0 N)).  A neutral
    droplet (mutant = resident) at every N is the control for a finite-size bias of the estimator.
(b) time and rate normalisation.  Every time unit the model's own per-cell birth and death rates
    ``(rb, rd) = Tissue.rates()`` are read for every cell; per type their means are the per-cell rates per
    unit time.  ``s_rates = <rb - rd>_m - <rb - rd>_r`` (time mean over the fitted window) is what
    d ln(f/(1-f))/dt must be in expectation; if it equals the logit slope at every N, s carries no
    N-dependent normalisation of time, and the N-dependence lives in the rates themselves.
(c) where the growth-rate difference sits.  Each cell is put in a shell by its neighbour distance to the
    other type: 1 = at the interface (a Voronoi neighbour of the other type), 2 = next, 3 = deeper (bulk).
    Per type and shell: the number of cells and their mean rb, rd.  The bulk difference
    ``g_m(3) - g_r(3)`` and the interface difference ``g_m(1) - g_r(1)`` against N say whether the
    per-cell growth rate itself depends on N or only the share of cells that sit at the interface.

s per run: least-squares slope of ln(f/(1-f)) over records with 0.02 < f < 0.98 (as Fig. 3).  s(N) of each
start geometry is fitted as s = A N^alpha (scipy curve_fit on the replicates, weighted by each size's spread;
95 % t-interval of alpha).  Each run is one run of the sweep runner (runs/size_scaling/<key>.json, every
setting in the key), so an interrupted study resumes.  Writes results/size_scaling.{md,csv,png}.
"""
from __future__ import annotations

import math
import time
import warnings
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import Growth
from tissue_env.sim import observables as obs
from tissue_env.sim.errors import SimulationError
from tissue_env.sim.scenes import DT, Invasion, resident
from tissue_env.sweep import Run, backend_kwargs, run_sweep, write_csv

SCRIPT = "-m studies.paper.size_scaling"
GEOMETRIES = ("droplet", "scattered", "stripe")
MUTANTS = ("a0x0.9", "neutral")
F_LO, F_HI = 0.02, 0.98
SHELLS = 3          # 1: interface, 2: next shell, 3: the bulk (3 and deeper)
PHASE = "solid"


def build(cfg, seed):
    """The invasion's tissue for one run.

    :param cfg: the run's config (``geometry``, ``mutant``, ``n0``, ``f0``).
    :param seed: the seed of the random start.
    :returns: the :class:`~tissue_env.sim.Tissue`, growth on.
    """
    res = resident(PHASE)
    mut = res.replace(a0=0.9 * res.a0) if cfg["mutant"] == "a0x0.9" else res
    geom = "droplet" if cfg["geometry"] == "stripe" else cfg["geometry"]
    t = Invasion(n0=cfg["n0"], resident=res, mutant=mut, f0=cfg["f0"], geometry=geom,
                 growth=Growth(law="area", sampler="exact")).build(seed=seed)
    if cfg["geometry"] == "stripe":
        ct = np.zeros(t.n, dtype=np.int64)
        ct[np.argsort(t.positions[:, 0], kind="stable")[: int(round(cfg["f0"] * t.n))]] = 1
        t.cell_types = ct
    return t


def shells(ct, nbrs):
    """Each cell's neighbour distance to the other type, capped at :data:`SHELLS`.

    :param ct: the cell types (0 resident, 1 mutant).
    :param nbrs: the Voronoi neighbours of each cell (:meth:`Tissue.neighbors`).
    :returns: an integer array, 1 for a cell with a neighbour of the other type.
    """
    deg = np.array([len(x) for x in nbrs])
    src = np.repeat(np.arange(len(ct)), deg)
    dst = np.concatenate(nbrs)
    start = np.concatenate([[0], np.cumsum(deg)[:-1]])
    d = np.full(len(ct), SHELLS, dtype=np.int64)
    front = np.add.reduceat((ct[dst] != ct[src]).astype(np.int64), start) > 0
    d[front] = 1
    for k in range(2, SHELLS):
        near = np.add.reduceat((d[dst] == k - 1).astype(np.int64), start) > 0
        new = near & (d == SHELLS)
        d[new] = k
    return d


def one_run(cfg, seed):
    """One invasion with the per-cell rates read every time unit.

    :param cfg: the run's config (``geometry``, ``mutant``, ``n0``, ``f0``, ``time``).
    :param seed: the seed.
    :returns: the records ``t, f, n`` and, per record, ``cnt``, ``rb``, ``rd`` of shape (2 types, SHELLS)
        (cell count and summed birth and death rates), ``end``, ``wall_s``.
    """
    c0 = time.perf_counter()
    t = build(cfg, seed)
    k = int(round(1.0 / DT))
    rec = {"t": [], "f": [], "n": [], "cnt": [], "rb": [], "rd": []}

    def record(i):
        ct = t.cell_types
        rb, rd = t.rates()
        d = shells(ct, t.neighbors()) - 1
        cnt, sb, sd = (np.zeros((2, SHELLS)) for _ in range(3))
        np.add.at(cnt, (ct, d), 1.0)
        np.add.at(sb, (ct, d), rb)
        np.add.at(sd, (ct, d), rd)
        rec["t"].append(i * k * DT)
        rec["f"].append(float(ct.mean()))
        rec["n"].append(int(t.n))
        rec["cnt"].append(cnt.tolist())
        rec["rb"].append(sb.tolist())
        rec["rd"].append(sd.tolist())

    record(0)
    end, err = "horizon", None
    for i in range(1, int(round(cfg["time"])) + 1):
        try:
            t.step(k, DT, substep=True)
        except SimulationError as e:
            end, err = "error", str(e)
            break
        record(i)
        if rec["f"][-1] in (0.0, 1.0):
            end = "extinct" if rec["f"][-1] == 0.0 else "fixed"
            break
    out = dict(rec, end=end, wall_s=time.perf_counter() - c0)
    if err is not None:
        out["error"] = err
    return out


def key(cfg, rep):
    """The run's file stem: every setting of the run.

    :param cfg: the run's config.
    :param rep: the replicate (its seed).
    :returns: e.g. ``solid_droplet_a0x0.9_n1024_f0.1_t100_dt0.01_r3``.
    """
    return (f"{PHASE}_{cfg['geometry']}_{cfg['mutant']}_n{cfg['n0']}_f{cfg['f0']:g}_t{cfg['time']:g}"
            f"_dt{DT:g}_r{rep}")


def design(args):
    """The study's groups (one config per group; replicates are seeds 0 .. reps-1).

    :param args: the parsed arguments.
    :returns: a list of configs, no duplicates.
    """
    groups = []
    for n in args.sizes:
        for geom in GEOMETRIES:
            groups.append(dict(geometry=geom, mutant="a0x0.9", n0=n, f0=0.1, time=args.time))
        groups.append(dict(geometry="droplet", mutant="neutral", n0=n, f0=0.1, time=args.time))
    for f0 in args.fractions:
        g = dict(geometry="droplet", mutant="a0x0.9", n0=args.f_n0, f0=f0, time=args.time)
        if g not in groups:
            groups.append(g)
    return groups


def reps_for(args, n0):
    """Replicates at a size: ``--reps``, and ``--reps-big`` above 1024 cells."""
    return args.reps if n0 <= 1024 else args.reps_big


def summarise(x):
    """One run's numbers: its logit slope and, over the same window, its rates by type and shell.

    :param x: the run's result (:func:`one_run`).
    :returns: a dict (``s``, ``s_rates``, per-type birth/death rates, per-shell net rates and shares), or None
        when the run has fewer than 5 records inside the window.
    """
    t, f = np.array(x["t"]), np.array(x["f"])
    ok = (f > F_LO) & (f < F_HI)
    if ok.sum() < 5:
        return None
    s = float(np.polyfit(t[ok], obs.logit(f[ok]), 1)[0])
    cnt, rb, rd = (np.array(x[k])[ok] for k in ("cnt", "rb", "rd"))   # (records, type, shell)
    ct = cnt.sum(axis=2)                                              # cells per type, per record
    b = rb.sum(axis=2) / ct
    d = rd.sum(axis=2) / ct
    g = b - d
    # the same rates weighted as the logit fit weights time: OLS slope of their running integral
    both = (f > 0) & (f < 1)
    tb = t[both]
    cb, bb, db = (np.array(x[k])[both] for k in ("cnt", "rb", "rd"))
    gb = (bb.sum(axis=2) - db.sum(axis=2)) / cb.sum(axis=2)
    gap = gb[:, 1] - gb[:, 0]
    integ = np.concatenate([[0.0], np.cumsum(0.5 * (gap[1:] + gap[:-1]) * np.diff(tb))])
    okb = (f[both] > F_LO) & (f[both] < F_HI)
    s_ols = float(np.polyfit(tb[okb], integ[okb], 1)[0]) if okb.sum() >= 5 else math.nan
    out = dict(s=s, s_rates=float(np.mean(g[:, 1] - g[:, 0])), s_rates_ols=s_ols, f_mean=float(f[ok].mean()),
               g_m=float(g[:, 1].mean()),
               n_ratio=float(np.mean(np.array(x["n"])[ok]) / x["n"][0]),
               b_m=float(b[:, 1].mean()), d_m=float(d[:, 1].mean()), b_r=float(b[:, 0].mean()),
               d_r=float(d[:, 0].mean()))
    with np.errstate(invalid="ignore", divide="ignore"):
        for ty, nm in ((1, "m"), (0, "r")):
            for sh in range(SHELLS):
                c = cnt[:, ty, sh].sum()
                out[f"g_{nm}{sh + 1}"] = float((rb[:, ty, sh].sum() - rd[:, ty, sh].sum()) / c) if c else math.nan
                out[f"w_{nm}{sh + 1}"] = float(np.mean(cnt[:, ty, sh] / ct[:, ty]))
    return out


def mean_ci(v):
    """Mean and 95 % t half-width of the finite values.

    :param v: values.
    :returns: ``(mean, half-width, n)``.
    """
    from scipy import stats

    v = np.asarray([y for y in v if np.isfinite(y)], dtype=float)
    if len(v) == 0:
        return math.nan, math.nan, 0
    if len(v) == 1:
        return float(v[0]), math.inf, 1
    return float(v.mean()), float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))), len(v)


def power_fit(ns, ys):
    """Fit y = A N^alpha to replicate values at several sizes.

    :param ns: the size of each value.
    :param ys: the values (one per replicate).
    :returns: ``(alpha, half-width of its 95 % interval, A)``; NaNs with fewer than 3 sizes or a non-positive
        mean.
    """
    from scipy import optimize, stats

    ns, ys = np.asarray(ns, dtype=float), np.asarray(ys, dtype=float)
    ok = np.isfinite(ys)
    ns, ys = ns[ok], ys[ok]
    sizes = np.unique(ns)
    if len(sizes) < 3 or np.mean(ys) <= 0:
        return math.nan, math.nan, math.nan
    sd = {n: ys[ns == n].std(ddof=1) if (ns == n).sum() > 1 else np.nan for n in sizes}
    pooled = np.nanmean(list(sd.values())) if np.isfinite(list(sd.values())).any() else math.nan
    if not (np.isfinite(pooled) and pooled > 0):
        pooled = 1.0
    sig = np.array([sd[n] if np.isfinite(sd[n]) and sd[n] > 0 else pooled for n in ns])
    means = np.array([ys[ns == n].mean() for n in sizes])
    pos = means > 0
    a_start, c_start = (np.polyfit(np.log(sizes[pos]), np.log(means[pos]), 1) if pos.sum() >= 2
                        else (0.0, np.log(np.mean(ys))))
    with warnings.catch_warnings():   # a flat series (e.g. every cell at the interface) has no covariance
        warnings.simplefilter("ignore", optimize.OptimizeWarning)
        p, cov = optimize.curve_fit(lambda n, la, al: np.exp(la) * n ** al, ns, ys, p0=(c_start, a_start),
                                    sigma=sig, absolute_sigma=False, maxfev=20000)
    hw = float(stats.t.ppf(0.975, len(ys) - 2) * math.sqrt(cov[1, 1]))
    return float(p[1]), hw, float(math.exp(p[0]))


def _ints(text):
    try:
        v = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{text!r} is not a comma-separated list of integers") from None
    return v


def _floats(text):
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{text!r} is not a comma-separated list of numbers") from None


def parse_args(argv=None):
    """The study's options, checked.

    :param argv: the arguments (None: the process's).
    :returns: the parsed arguments (``sizes`` and ``fractions`` as lists).
    """
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/size_scaling")
    ap.add_argument("--sizes", default="64,128,256,512,1024,2048,4096", help="tissue sizes N0 (comma-separated)")
    ap.add_argument("--fractions", default="0.025,0.05,0.1,0.2,0.4", help="droplet f0 at --f-n0 (comma-separated)")
    ap.add_argument("--f-n0", type=int, default=1024, help="N0 of the f0 series (default 1024)")
    ap.add_argument("--reps", type=int, default=12, help="replicates per setting up to 1024 cells (default 12)")
    ap.add_argument("--reps-big", type=int, default=8, help="replicates per setting above 1024 cells (default 8)")
    ap.add_argument("--time", type=float, default=100.0, help="time of each run (default 100)")
    args = cli.parse(ap, SCRIPT, argv)
    try:
        args.sizes, args.fractions = _ints(args.sizes), _floats(args.fractions)
    except ValueError as e:
        ap.error(str(e))
    if not args.sizes or min(args.sizes) < 16 or min(args.sizes + [args.f_n0]) < 16:
        ap.error(f"--sizes {args.sizes} / --f-n0 {args.f_n0}: allowed: integers >= 16")
    if not args.fractions or not all(0 < f < 1 and f * args.f_n0 >= 1 for f in args.fractions):
        ap.error(f"--fractions {args.fractions}: allowed: 0 < f0 < 1 with f0 * --f-n0 >= 1")
    if min(s * 0.1 for s in args.sizes) < 1:
        ap.error(f"--sizes {args.sizes}: f0 = 0.1 of the smallest gives no mutant; allowed: N0 >= 16")
    if args.reps < 2 or args.reps_big < 2:
        ap.error(f"--reps {args.reps} / --reps-big {args.reps_big}: allowed: >= 2 (intervals need 2)")
    if not (math.isfinite(args.time) and args.time >= 5):
        ap.error(f"--time {args.time:g}: allowed: >= 5 (the slope needs 5 records)")
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: allowed: >= 1")
    return args


def run_study(args):
    """Run (or resume) the study and write its report, table and figure.

    :param args: the parsed arguments (:func:`parse_args`).
    :returns: the table's rows (one per setting).
    """
    out = Path(args.out)
    groups = design(args)
    runs = [Run(key(g, r), g, seed=r) for g in groups for r in range(reps_for(args, g["n0"]))]
    c0 = time.perf_counter()
    res = run_sweep(runs, one_run, Path(args.runs), workers=args.workers, desc="size scaling",
                    **backend_kwargs(args))
    el = time.perf_counter() - c0
    rows, per_run, failed, walls = [], {}, [], []
    for g in groups:
        sums = []
        for r in range(reps_for(args, g["n0"])):
            x = res.get(key(g, r))
            if x is None or not x["ok"] or x["result"]["end"] == "error":
                failed.append((key(g, r), (x or {}).get("error") or (x or {}).get("result", {}).get("error")))
                continue
            walls.append((g["n0"], x["result"]["wall_s"]))
            sm = summarise(x["result"])
            if sm is not None:
                sums.append(dict(sm, end=x["result"]["end"]))
        per_run[tuple(sorted(g.items()))] = sums
        row = dict(g, runs=len(sums), extinct=sum(x["end"] == "extinct" for x in sums),
                   fixed=sum(x["end"] == "fixed" for x in sums))
        for k in ("s", "s_rates", "s_rates_ols", "f_mean", "g_m", "b_m", "d_m", "b_r", "d_r", "n_ratio", "g_m1", "g_m2",
                  "g_m3", "g_r1", "g_r2", "g_r3", "w_m1", "w_m2", "w_m3", "w_r1", "w_r2", "w_r3"):
            row[k], row[k + "_ci"], _ = mean_ci([x[k] for x in sums])
        for a, b in (("1", "1"), ("3", "3")):
            row[f"dg{a}"], row[f"dg{a}_ci"], _ = mean_ci([x[f"g_m{a}"] - x[f"g_r{b}"] for x in sums])
        rows.append(row)
    out.mkdir(exist_ok=True)
    cols = list(rows[0].keys())
    write_csv(rows, out / "size_scaling.csv", cols)

    def series(geom, mutant="a0x0.9", f0=0.1):
        return [r for r in rows if r["geometry"] == geom and r["mutant"] == mutant and r["f0"] == f0
                and r["n0"] in args.sizes]

    def fit(geom, quantity, mutant="a0x0.9"):
        ns, ys = [], []
        for g in groups:
            if g["geometry"] == geom and g["mutant"] == mutant and g["f0"] == 0.1 and g["n0"] in args.sizes:
                for x in per_run[tuple(sorted(g.items()))]:
                    ns.append(g["n0"])
                    ys.append(quantity(x))
        return power_fit(ns, ys)

    fits = {}
    for geom in GEOMETRIES:
        fits[(geom, "s")] = fit(geom, lambda x: x["s"])
    fits[("droplet", "dg1")] = fit("droplet", lambda x: x["g_m1"] - x["g_r1"])
    fits[("droplet", "w_m1")] = fit("droplet", lambda x: x["w_m1"])
    fits[("stripe", "w_m1")] = fit("stripe", lambda x: x["w_m1"])
    fits[("droplet", "s_inf")] = inverse_root_fit(groups, per_run, args, "droplet")
    fits[("stripe", "s_inf")] = inverse_root_fit(groups, per_run, args, "stripe")
    for geom in GEOMETRIES:
        share_model(series_rows(rows, geom, args))
    wall_by_n = {n: float(np.median([w for m, w in walls if m == n])) for n in sorted({m for m, _ in walls})}
    reps_txt = (f"{args.reps} replicates (seeds 0-{args.reps - 1}) per setting up to 1024 cells"
                + (f", {args.reps_big} (seeds 0-{args.reps_big - 1}) above" if max(args.sizes + [args.f_n0]) > 1024
                   else ""))
    lines = report.header(
        "Why a droplet's s falls with N: interface, time normalisation, or the growth rate", args.command,
        f"Mutant a0 x 0.9 in the solid resident (p0 = 3.3), paper convention, area coupling, exact sampler, "
        f"dt = {DT:g}, to t = {args.time:g}; sizes N0 = {', '.join(map(str, args.sizes))} at f0 = 0.1 (droplet, "
        f"scattered, stripe; neutral droplet as the control); droplet f0 = "
        f"{', '.join(f'{f:g}' for f in args.fractions)} at N0 = {args.f_n0}.  "
        f"{reps_txt}.  s: slope of ln(f/(1-f)) over 0.02 < f < 0.98; s_rates: time mean of "
        f"<rb - rd>_mutant - <rb - rd>_resident over the same records, from Tissue.rates() read every time unit.  "
        f"Entries: mean +- 95 % t half-width over replicates.  {len(runs)} runs "
        f"({sum(w for _, w in walls) / 60:.0f} min of run time in all), one process "
        f"(--workers {args.workers}) on a machine shared with another long study; median wall time per run "
        + ", ".join(f"{w:.1f} s at {n}" for n, w in wall_by_n.items())
        + f"; this call {el:.0f} s (finished runs are reused from {args.runs}/).")
    if failed:
        lines += [f"Failed runs ({len(failed)}): " + "; ".join(f"{k}: {e}" for k, e in failed[:5]), ""]

    def pm(r, k, fmt="+.4f"):
        return f"{r[k]:{fmt}} +- {r[k + '_ci']:.4f}"

    lines += ["## Scaling law", "", "s = A N^alpha fitted to the replicates (95 % interval of alpha):", "",
              "| start | quantity | alpha | A |", "|---|---|---|---|"]
    names = {"s": "s", "dg1": "g_m - g_r at the interface (shell 1)", "w_m1": "share of mutants at the interface"}
    for (geom, q), fv in fits.items():
        if q != "s_inf":
            al, hw, a = fv
            lines.append(f"| {geom} | {names[q]} | {al:+.3f} +- {hw:.3f} | {a:.4g} |")
    lines += ["", "Interface plus bulk, s = s_inf + B N^-1/2 (linear least squares on the replicates, 95 % "
              "intervals):", ""]
    for geom in ("droplet", "stripe"):
        si, si_hw, b, b_hw = fits[(geom, "s_inf")]
        lines.append(f"- {geom}: s_inf = {si:+.4f} +- {si_hw:.4f}, B = {b:.3f} +- {b_hw:.3f}")
    lines += ["", "Share model.  The box holds the cell number (N / N0 within 5 %), so the residents lose what the "
              "mutants gain, g_r = -f g_m / (1 - f), and s = g_m - g_r = g_m / (1 - f): s is set by the mutant's "
              "per-cell net rate g_m = sum over shells k of w_m(k) g_m(k).  g_m,share holds each shell's rate "
              "g_m(k) at its mean over all sizes of that start (weighted by the shell's share) and takes only "
              "the shares w_m(k, N) at N.  If it "
              "follows g_m, the N-dependence is where the mutant cells sit, not how fast a cell at a given place "
              "grows.", "", "| start | N0 | s | g_m / (1 - f) | g_m | g_m,share | mean f |",
              "|---|---|---|---|---|---|---|"]
    for geom in ("droplet", "stripe", "scattered"):
        for r in series_rows(rows, geom, args):
            lines.append(f"| {geom} | {r['n0']} | {pm(r, 's')} | {r['g_m'] / (1 - r['f_mean']):+.4f} | "
                         f"{pm(r, 'g_m')} | {r['g_m_share']:+.4f} | {r['f_mean']:.3f} |")
    lines += ["", "## (a) The interface: s against N for three starts, and the droplet against f0", "",
              "| N0 | droplet s | scattered s | stripe s | neutral droplet s | droplet: mutants at interface | "
              "stripe: mutants at interface | scattered: mutants at interface |", "|---|---|---|---|---|---|---|---|"]
    for n in args.sizes:
        by = {(r["geometry"], r["mutant"]): r for r in rows if r["n0"] == n and r["f0"] == 0.1}
        d, sc, st, nu = by[("droplet", "a0x0.9")], by[("scattered", "a0x0.9")], by[("stripe", "a0x0.9")], \
            by[("droplet", "neutral")]
        lines.append(f"| {n} | {pm(d, 's')} | {pm(sc, 's')} | {pm(st, 's')} | {pm(nu, 's')} | "
                     f"{d['w_m1']:.3f} | {st['w_m1']:.3f} | {sc['w_m1']:.3f} |")
    lines += ["", f"Droplet at N0 = {args.f_n0}:", "", "| f0 | s | mutants at interface | g_m - g_r at interface | "
              "g_m - g_r in the bulk (shell 3) | extinct/fixed |", "|---|---|---|---|---|---|"]
    for r in sorted((r for r in rows if r["geometry"] == "droplet" and r["mutant"] == "a0x0.9"
                     and r["n0"] == args.f_n0), key=lambda r: r["f0"]):
        lines.append(f"| {r['f0']:g} | {pm(r, 's')} | {r['w_m1']:.3f} | {pm(r, 'dg1')} | {pm(r, 'dg3')} | "
                     f"{r['extinct']}/{r['fixed']} |")
    lines += ["", "## (b) Time and rate normalisation: per-cell birth and death rates per unit time", "",
              "s_rates weights every record alike; s_rates (fit weights) is the OLS slope, over the fitted "
              "window, of the running time integral of the same rate gap, i.e. the rates weighted in time as the "
              "logit fit weights them: it is what the logit slope must equal in expectation.  Birth and death: "
              "per cell and unit time, time means.", "",
              "| start | N0 | s (logit slope) | s_rates | s_rates (fit weights) | mutant birth | mutant death | "
              "resident birth | resident death | N / N0 |", "|---|---|---|---|---|---|---|---|---|---|"]
    for geom in GEOMETRIES + ("neutral",):
        for r in (series(geom) if geom != "neutral" else series("droplet", "neutral")):
            lines.append(f"| {geom} | {r['n0']} | {pm(r, 's')} | {pm(r, 's_rates')} | {pm(r, 's_rates_ols')} | "
                         f"{r['b_m']:.4f} | "
                         f"{r['d_m']:.4f} | {r['b_r']:.4f} | {r['d_r']:.4f} | {r['n_ratio']:.3f} |")
    lines += ["", "## (c) Net growth rate g = rb - rd per cell, by shell (1 = interface, 3 = bulk)", "",
              "| start | N0 | g_m(1) | g_m(2) | g_m(3) | g_r(1) | g_r(2) | g_r(3) | g_m - g_r, interface | "
              "g_m - g_r, bulk | mutant shares (1/2/3) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for geom in ("droplet", "stripe", "scattered"):
        for r in series(geom):
            lines.append(f"| {geom} | {r['n0']} | {r['g_m1']:+.4f} | {r['g_m2']:+.4f} | {r['g_m3']:+.4f} | "
                         f"{r['g_r1']:+.4f} | {r['g_r2']:+.4f} | {r['g_r3']:+.4f} | {pm(r, 'dg1')} | "
                         f"{pm(r, 'dg3')} | {r['w_m1']:.2f}/{r['w_m2']:.2f}/{r['w_m3']:.2f} |")
    lines += ["", "Shares and shell rates are time means over the fitted window; a shell a type does not reach "
              "(no bulk in a scattered start) is NaN.", "", "![size scaling](size_scaling.png)", ""]
    report.write(out / "size_scaling.md", lines, echo=True)
    plot(rows, fits, args, out / "size_scaling.png")
    return rows


def plot(rows, fits, args, path):
    """The figure: s against N (log axes) per start with the fits; s against the mutants' interface share;
    the mutant's per-cell net growth rate by shell against N.

    :param rows: the table's rows.
    :param fits: ``{(geometry, quantity): (alpha, half-width, A)}``.
    :param args: the parsed arguments.
    :param path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(17, 5))
    ax = axs[0]
    for geom, col in zip(GEOMETRIES, ("C0", "C1", "C2")):
        rs = [r for r in rows if r["geometry"] == geom and r["mutant"] == "a0x0.9" and r["f0"] == 0.1
              and r["n0"] in args.sizes]
        ns = np.array([r["n0"] for r in rs])
        ax.errorbar(ns, [r["s"] for r in rs], yerr=[r["s_ci"] for r in rs], fmt="o", color=col, capsize=3)
        al, hw, a = fits[(geom, "s")]
        if np.isfinite(al):
            xx = np.geomspace(ns.min(), ns.max(), 50)
            ax.plot(xx, a * xx ** al, "-", color=col, label=f"{geom}: alpha = {al:+.2f} +- {hw:.2f}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("N0")
    ax.set_ylabel("s")
    ax.set_title("(a) s against N, f0 = 0.1 (neutral control: table)")
    ax.legend(fontsize=8)
    ax = axs[1]
    for geom, col in zip(GEOMETRIES, ("C0", "C1", "C2")):
        rs = [r for r in rows if r["geometry"] == geom and r["mutant"] == "a0x0.9"]
        ax.errorbar([r["w_m1"] for r in rs], [r["s"] for r in rs], yerr=[r["s_ci"] for r in rs], fmt="o",
                    color=col, capsize=3, label=geom)
    for r in rows:
        if r["geometry"] == "droplet" and r["mutant"] == "a0x0.9" and r["n0"] == args.f_n0:
            ax.annotate(f"f0={r['f0']:g}", (r["w_m1"], r["s"]), fontsize=7)
    ax.set_xlabel("share of mutant cells at the interface (time mean)")
    ax.set_ylabel("s")
    ax.set_title("(a) s against the interface share (all N and f0)")
    ax.legend(fontsize=8)
    ax = axs[2]
    for geom, col in zip(GEOMETRIES, ("C0", "C1", "C2")):
        rs = series_rows(rows, geom, args)
        ns = np.array([r["n0"] for r in rs])
        for k, (fmt, nm) in enumerate((("o-", "interface"), ("^:", "shell 2"), ("s--", "bulk")), start=1):
            if geom == "scattered" and k > 1:
                continue
            ax.errorbar(ns * 1.04 ** (k - 1), [r[f"g_m{k}"] for r in rs], yerr=[r[f"g_m{k}_ci"] for r in rs],
                        fmt=fmt, color=col, capsize=2, mfc="none" if k > 1 else col, label=f"{geom}: {nm}")
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xscale("log")
    ax.set_xlabel("N0")
    ax.set_ylabel("mutant net rate rb - rd per cell")
    ax.set_title("(c) the mutant's per-cell growth rate by shell")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def inverse_root_fit(groups, per_run, args, geom):
    """Fit s = s_inf + B N^-1/2 to the replicates of one start (f0 = 0.1, the study's sizes).

    :param groups: the study's configs.
    :param per_run: ``{config items: [run summaries]}``.
    :param args: the parsed arguments.
    :param geom: the start geometry.
    :returns: ``(s_inf, its 95 % half-width, B, its 95 % half-width)``.
    """
    from scipy import stats

    x, y = [], []
    for g in groups:
        if g["geometry"] == geom and g["mutant"] == "a0x0.9" and g["f0"] == 0.1 and g["n0"] in args.sizes:
            for r in per_run[tuple(sorted(g.items()))]:
                x.append(g["n0"] ** -0.5)
                y.append(r["s"])
    if len(set(x)) < 3:
        return (math.nan,) * 4
    lr = stats.linregress(x, y)
    q = stats.t.ppf(0.975, len(x) - 2)
    return float(lr.intercept), float(q * lr.intercept_stderr), float(lr.slope), float(q * lr.stderr)


def share_model(rs):
    """Set ``g_m_share`` on each row: the mutant's shell shares at that size with its per-shell growth rates
    averaged over sizes.

    :param rs: the rows of one start geometry (f0 = 0.1), one per size.
    """
    ref = {}
    for k in range(1, SHELLS + 1):   # weighted by the shell's share: a nearly empty shell is noise
        v = [(r[f"g_m{k}"], r[f"w_m{k}"]) for r in rs if np.isfinite(r[f"g_m{k}"]) and r[f"w_m{k}"] > 0]
        ref[k] = float(np.average([g for g, _ in v], weights=[w for _, w in v])) if v else 0.0
    for r in rs:
        r["g_m_share"] = float(sum(np.nan_to_num(r[f"w_m{k}"]) * ref[k] for k in range(1, SHELLS + 1)))


def series_rows(rows, geom, args):
    """The f0 = 0.1 rows of one start geometry at the study's sizes.

    :param rows: the table's rows.
    :param geom: the start geometry.
    :param args: the parsed arguments.
    :returns: the rows, in size order.
    """
    return sorted((r for r in rows if r["geometry"] == geom and r["mutant"] == "a0x0.9" and r["f0"] == 0.1
                   and r["n0"] in args.sizes), key=lambda r: r["n0"])


def main(argv=None):
    """Entry point: ``python -m studies.paper.size_scaling``.

    :param argv: the arguments (None: the process's).
    """
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
