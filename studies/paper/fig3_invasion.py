"""Paper Fig. 3 and its parameter table: invasion by single-parameter mutants.

    python -m studies.paper.fig3_invasion [--n0 1024] [--reps 10] [--time 100] [--workers 2]

For each competition parameter the mutant differs from the resident by about
10 % (a0 x 0.9; p0 x 1.1 and x 0.9, to see both signs; gamma, K, lam, v0, Dr
x 1.1; r0 from 0 to 0.05, since 10 % of 0 is nothing), plus a neutral mutant
(identical to the resident) as the null reference.  Solid (p0 = 3.3) and
liquid (p0 = 4.0) residents, a droplet at f0 = 0.1, area coupling, exact
sampler, dt = 0.01, `reps` replicates up to t = `time`.  s per replicate is
the least-squares slope of ln(f/(1-f)) over times with 0.02 < f < 0.98; the
table gives the mean and 95 % t-interval over replicates, "significant" when
the interval excludes 0.  The a0, p0 and neutral mutants are also run in the
cellGPU convention (K and gamma doubled) to show whether the figure changes.

Each replicate is one run of the sweep runner: runs/fig3/<key>.json
is written as it finishes, so an interrupted study resumes where it stopped.
Writes results/fig3_invasion.{md,csv,png}.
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
from tissue_env.sim.scenes import Invasion, resident, run_invasion
from tissue_env.sweep import Run, backend_kwargs, run_sweep, write_csv

SCRIPT = "-m studies.paper.fig3_invasion"

# name -> (parameter, how the mutant's value is made from the resident's)
MUTANTS = {
    "neutral": (None, None),
    "a0 x0.9": ("a0", lambda v: 0.9 * v),
    "p0 x1.1": ("p0", lambda v: 1.1 * v),
    "p0 x0.9": ("p0", lambda v: 0.9 * v),
    "gamma x1.1": ("gamma", lambda v: 1.1 * v),
    "K x1.1": ("K", lambda v: 1.1 * v),
    "lam x1.1": ("lam", lambda v: 1.1 * v),
    "r0 0.05": ("r0", lambda v: 0.05),
    "v0 x1.1": ("v0", lambda v: 1.1 * v),
    "Dr x1.1": ("Dr", lambda v: 1.1 * v),
}
CELLGPU_MUTANTS = ("neutral", "a0 x0.9", "p0 x1.1")
F_LO, F_HI = 0.02, 0.98


def scene_for(cfg):
    res = resident(cfg["phase"])
    par, fn = MUTANTS[cfg["mutant"]]
    mut = res if par is None else res.replace(**{par: fn(getattr(res, par))})
    return Invasion(n0=cfg["n0"], resident=res, mutant=mut, f0=0.1, geometry="droplet",
                    growth=Growth(law="area", sampler="exact"), convention=cfg["convention"])


def one_run(cfg, seed):
    c0 = time.perf_counter()
    rec = run_invasion(scene_for(cfg).build(seed=seed), t_end=cfg["time"], every=1.0)
    rec["wall_s"] = time.perf_counter() - c0
    return rec


def slope(t, f):
    g = np.where((f > F_LO) & (f < F_HI), f, np.nan)
    ok = np.isfinite(g)
    return np.polyfit(t[ok], obs.logit(g[ok]), 1)[0] if ok.sum() >= 5 else math.nan


def key(cfg, rep):
    return f"{cfg['convention']}_{cfg['phase']}_{cfg['mutant'].replace(' ', '_')}_n{cfg['n0']}_t{cfg['time']:g}_r{rep}"


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/fig3")
    ap.add_argument("--n0", type=int, default=1024)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--time", type=float, default=100.0)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    out = Path(args.out)
    groups = []
    for conv in ("paper", "cellgpu"):
        for phase in ("solid", "liquid"):
            for m in MUTANTS:
                if conv == "cellgpu" and m not in CELLGPU_MUTANTS:
                    continue
                groups.append(dict(convention=conv, phase=phase, mutant=m, n0=args.n0, time=args.time))
    runs = [Run(key(g, r), g, seed=r) for g in groups for r in range(args.reps)]
    c0 = time.perf_counter()
    res = run_sweep(runs, one_run, Path(args.runs), workers=args.workers, desc="fig3 invasions",
                    **backend_kwargs(args))
    el = time.perf_counter() - c0
    rows, curves, failed = [], {}, []
    wall = []
    for g in groups:
        recs = []
        for r in range(args.reps):
            x = res.get(key(g, r))
            if x is None or not x["ok"] or x["result"]["end"] == "error":
                failed.append((key(g, r), (x or {}).get("error") or (x or {}).get("result", {}).get("error")))
                continue
            recs.append(x["result"])
            wall.append(x["result"]["wall_s"])
        sl = np.array([slope(np.array(x["t"]), np.array(x["f"])) for x in recs])
        sl = sl[np.isfinite(sl)]
        ends = [x["end"] for x in recs]
        from scipy import stats
        if len(sl) >= 2:
            se = sl.std(ddof=1) / math.sqrt(len(sl))
            s, hw = sl.mean(), stats.t.ppf(0.975, len(sl) - 1) * se
            pval = float(2 * stats.t.sf(abs(s) / se, len(sl) - 1)) if se > 0 else 0.0
        else:
            s, hw, pval = (sl[0] if len(sl) else math.nan), math.inf, math.nan
        par, fn = MUTANTS[g["mutant"]]
        rv = getattr(resident(g["phase"]), par) if par else math.nan
        rows.append(dict(g, resident_value=rv, mutant_value=fn(rv) if par else math.nan, s=s, ci95=hw, p=pval,
                         significant=bool(abs(s) > hw), n_fit=len(sl), extinct=ends.count("extinct"),
                         fixed=ends.count("fixed"), substeps=sum(x.get("substeps", 0) for x in recs)))
        curves[(g["convention"], g["phase"], g["mutant"])] = recs
    for conv in ("paper", "cellgpu"):
        m_tests = sum(r["convention"] == conv and r["mutant"] != "neutral" for r in rows)
        for r in rows:
            if r["convention"] == conv:
                r["bonferroni"] = bool(r["p"] < 0.05 / m_tests)
    hdr = ["convention", "phase", "mutant", "resident_value", "mutant_value", "s", "ci95", "p", "significant",
           "bonferroni", "n_fit", "extinct", "fixed", "substeps"]
    out.mkdir(exist_ok=True)
    write_csv(rows, out / "fig3_invasion.csv", hdr)
    med_wall = float(np.median(wall)) if wall else math.nan
    lines = report.header(
        "Fig. 3: invasion by single-parameter mutants (and the paper's parameter table)", args.command,
        f"N0 = {args.n0}, droplet f0 = 0.1, "
        f"area coupling (lam = 1, r0 = 0 for residents), exact sampler, dt = 0.01, {args.reps} replicates "
        f"to t = {args.time:g}; s = slope of ln(f/(1-f)) over 0.02 < f < 0.98 per replicate, mean +- 95 % "
        f"t-interval. Median wall time per run {med_wall:.1f} s (1 process per core, 2 cores); this call "
        f"{el:.0f} s (finished runs are reused from {args.runs}/).")
    if failed:
        lines += [f"Failed runs ({len(failed)}): " + "; ".join(f"{k}: {e}" for k, e in failed[:5]), ""]
    for conv in ("paper", "cellgpu"):
        lines += [f"## Convention: {conv}" + (" (K, gamma doubled)" if conv == "cellgpu" else ""), "",
                  "| mutant | solid s (95 % CI) | p | liquid s (95 % CI) | p | extinct/fixed (solid; liquid) |",
                  "|---|---|---|---|---|---|"]
        for m in MUTANTS:
            rs = {r["phase"]: r for r in rows if r["convention"] == conv and r["mutant"] == m}
            if not rs:
                continue
            so, li = rs["solid"], rs["liquid"]
            def pv(r):
                return f"{r['p']:.1g}" + (" **" if r["bonferroni"] else (" *" if r["significant"] else ""))

            lines.append(f"| {m} | {so['s']:+.4f} +- {so['ci95']:.4f} | {pv(so)} | "
                         f"{li['s']:+.4f} +- {li['ci95']:.4f} | {pv(li)} | "
                         f"{so['extinct']}/{so['fixed']}; {li['extinct']}/{li['fixed']} |")
        lines.append("")
    lines += ["p: two-sided t-test of s = 0 over replicates; * p < 0.05, ** significant after Bonferroni over "
              "the non-neutral rows of the table (p < 0.05 / rows). Steps split by the stability or rate guard: "
              f"{sum(r['substeps'] for r in rows)} in all runs.", "", "![Fig. 3](fig3_invasion.png)", ""]
    report.write(out / "fig3_invasion.md", lines, echo=True)
    plot(curves, rows, out / "fig3_invasion.png")


def plot(curves, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [m for m in MUTANTS]
    fig, axs = plt.subplots(2, 5, figsize=(20, 7.5), sharex=True)
    for ax, m in zip(axs.ravel(), names):
        for phase, ls, col in (("solid", "-", "C0"), ("liquid", ":", "C3")):
            recs = curves.get(("paper", phase, m), [])
            if not recs:
                continue
            for x in recs:
                f = np.array(x["f"])
                g = np.where((f > 0) & (f < 1), f, np.nan)
                ax.plot(x["t"], obs.logit(g), ls, color=col, lw=0.5, alpha=0.35)
            T = max(len(x["t"]) for x in recs)
            t = np.array(max(recs, key=lambda x: len(x["t"]))["t"])
            L = np.full((len(recs), T), np.nan)
            for i, x in enumerate(recs):
                f = np.array(x["f"])
                L[i, : len(f)] = obs.logit(np.where((f > 0) & (f < 1), f, np.nan))
            r = next(r for r in rows if r["convention"] == "paper" and r["phase"] == phase and r["mutant"] == m)
            with warnings.catch_warnings():  # times after every replicate ended are all-NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean_l = np.nanmean(L, axis=0)
            ax.plot(t, mean_l, ls, color=col, lw=2.2,
                    label=f"{phase}: s = {r['s']:+.4f} +- {r['ci95']:.4f}")
        ax.set_title(f"mutant {m}")
        ax.axhline(obs.logit(0.1), color="0.6", lw=0.6)
        ax.legend(fontsize=7, loc="best")
        ax.set_xlabel("time")
        ax.set_ylabel("ln(f / (1 - f))")
    fig.suptitle("Invasion from a droplet at f0 = 0.1: solid-like resident p0 = 3.3 (solid lines), "
                 "liquid-like p0 = 4.0 (dotted); thin: replicates, thick: mean of ln(f/(1-f))")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
