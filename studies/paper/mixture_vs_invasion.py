"""Why the no-growth mixture overestimates s: geometry or growth?

    python -m studies.paper.mixture_vs_invasion [--n0 1024] [--reps 4]

Run after python -m studies.paper.fig3_invasion (it reads runs/fig3/).  Mutant
a0_m = 0.9 in the solid (p0 = 3.3) and liquid (4.0) residents.  The estimate
s_gap = lam (<a_m - a0_m> - <a_r - a0_r>) is computed in five settings that
change one thing at a time:

1. no-growth 50-50 random mixture (the paper's predictor);
2. no-growth random mixture at f = 0.1;
3. no-growth droplet at f = 0.1 (the invasion's starting geometry, frozen);
4. inside the growing invasions of Fig. 3 (mean over records with
   0.05 < f < 0.95; growth on, droplet);
5. the invasions' measured s (slope of ln(f/(1-f))).
(1 -> 2: fraction; 2 -> 3: geometry; 3 -> 4: growth; 4 vs 5: whether the
area gap is what drives selection.)  Each static setting: `reps` tissues,
20 time units equilibration, 30 samples one time unit apart, s.e. over tissues.
Writes results/mixture_vs_invasion.md.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import observables as obs
from tissue_env.sim.scenes import DT, Invasion, NoGrowthMixture, resident

SCRIPT = "-m studies.paper.mixture_vs_invasion"


def static_gap(build, reps, lam, a0_m, a0_r):
    vals = []
    for r in report.progress(range(reps), "tissues"):
        t = build(r)
        t.growth = None
        t.step(2000, DT, substep=True)
        ct = t.cell_types
        g = []
        for _ in range(30):
            t.step(100, DT, substep=True)
            a = t.areas()
            g.append(lam * ((a[ct == 1] - a0_m).mean() - (a[ct == 0] - a0_r).mean()))
        vals.append(np.mean(g))
    vals = np.array(vals)
    return float(vals.mean()), float(vals.std(ddof=1) / math.sqrt(len(vals)))


def invasion_gap(run_dir, phase, n0, lam, a0_m, a0_r):
    gaps, slopes = [], []
    for p in sorted(Path(run_dir).glob(f"paper_{phase}_a0_x0.9_n{n0}_*.json")):
        x = json.loads(p.read_text())
        if not x["ok"]:
            continue
        r = x["result"]
        f = np.array(r["f"])
        ok = (f > 0.05) & (f < 0.95)
        am, ar = np.array(r["area_m"], dtype=float), np.array(r["area_r"], dtype=float)
        gaps.append(lam * np.mean((am[ok] - a0_m) - (ar[ok] - a0_r)))
        t = np.array(r["t"])
        slopes.append(np.polyfit(t[ok], obs.logit(f[ok]), 1)[0])
    if len(gaps) < 2:
        raise SystemExit(f"no Fig. 3 runs for {phase} in {run_dir}: run python -m studies.paper.fig3_invasion first")
    g, s = np.array(gaps), np.array(slopes)
    se = lambda v: float(v.std(ddof=1) / math.sqrt(len(v)))  # noqa: E731
    return float(g.mean()), se(g), float(s.mean()), se(s)


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--fig3-runs", default="runs/fig3", help="the Fig. 3 study's runs (default: runs/fig3)")
    ap.add_argument("--n0", type=int, default=1024)
    ap.add_argument("--reps", type=int, default=4)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    c0 = time.perf_counter()
    lines = report.header("Mixture against invasion: where the no-growth prediction goes wrong", args.command,
                          f"N0 = {args.n0}, mutant a0_m = 0.9, paper convention; static settings: {args.reps} "
                          f"tissues x 30 samples; invasions: the Fig. 3 runs ({args.fig3_runs}).  Entries: "
                          f"lam (<a_m - a0_m> - <a_r - a0_r>) +- s.e.")
    lines += ["| resident | 1. mixture 50-50 | 2. mixture f = 0.1 | 3. static droplet f = 0.1 | "
              "4. inside the growing invasion | 5. invasion s |", "|---|---|---|---|---|---|"]
    for phase in ("solid", "liquid"):
        res = resident(phase)
        mut = res.replace(a0=0.9)
        args_g = (args.reps, res.lam, mut.a0, res.a0)
        m50 = static_gap(lambda r, res=res, mut=mut: NoGrowthMixture(n0=args.n0, resident=res, mutant=mut)
                         .build(seed=100 + r), *args_g)
        m10 = static_gap(lambda r, res=res, mut=mut: NoGrowthMixture(n0=args.n0, resident=res, mutant=mut, fraction=0.1)
                         .build(seed=200 + r), *args_g)
        d10 = static_gap(lambda r, res=res, mut=mut: Invasion(n0=args.n0, resident=res, mutant=mut, f0=0.1)
                         .build(seed=300 + r), *args_g)
        g, gse, s, sse = invasion_gap(Path(args.fig3_runs), phase, args.n0, res.lam, mut.a0, res.a0)
        lines.append(f"| {phase} (p0 = {res.p0:g}) | {m50[0]:+.4f} +- {m50[1]:.4f} | {m10[0]:+.4f} +- {m10[1]:.4f} | "
                     f"{d10[0]:+.4f} +- {d10[1]:.4f} | {g:+.4f} +- {gse:.4f} | {s:+.4f} +- {sse:.4f} |")
        report.say(lines[-1])
    lines += ["", f"{time.perf_counter() - c0:.0f} s."]
    report.write(Path(args.out) / "mixture_vs_invasion.md", lines, echo=True)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
