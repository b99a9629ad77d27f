"""Paper Fig. 5 and the p0 sign question: full invasions against the
no-growth-mixture and mean-field predictions.

    python -m studies.paper.fig5_predictors [--n0 400] [--reps 10] [--time 60]

Resident: the Fig. 5 preset (p0 = 3.63, a0 = 1, K = gamma = 1, v0 = 0.05,
Dr = 1, lam = 1, r0 = 0), area coupling, exact sampler, dt = 0.01.  Two
mutants: a0_m = 0.9 (Fig. 5) and p0_m = 3.63 * 1.1 (the parameter whose sign
the paper's table and text disagree on).  For each:
- invasion: a droplet at f0 = 0.1 (a0 mutant) or 0.5 (p0 mutant, to see
  either sign), and the a0 mutant scattered at f0 = 0.5, `reps` replicates; s = slope of ln(f/(1-f)) over the times
  with 0.05 < f < 0.95, mean and 95 % interval over replicates;
- no-growth mixture (50-50, no growth code): s = lam (<a_m> - a0_m -
  (<a_r> - a0_r)) from 100-step samples after equilibration, with its
  standard error;
- mean field with c = dp/da fitted on the mixture and with the hexagon c.
Writes results/fig5_predictors.md, .csv and .png.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import Growth
from tissue_env.sim import observables as obs
from tissue_env.sim.scenes import DT, Invasion, NoGrowthMixture, resident

SCRIPT = "-m studies.paper.fig5_predictors"


def invasion_slopes(scene, reps, n_steps, every=100):
    times = np.arange(0, n_steps + 1, every) * DT
    F = []
    gaps = []  # lam (<a - a0>_m - <a - a0>_r) measured inside the growing tissue
    res, mut = scene.resident, scene.mutant
    for r in report.progress(range(reps), "invasions"):
        t = scene.build(seed=r)
        fs = [obs.mutant_fraction(t)]
        for _ in range(n_steps // every):
            t.step(every, DT)
            fs.append(obs.mutant_fraction(t))
            if 0.05 < fs[-1] < 0.95:
                a, ct = t.areas(), t.cell_types
                gaps.append(res.lam * ((a[ct == 1] - mut.a0).mean() - (a[ct == 0] - res.a0).mean()))
            if fs[-1] in (0.0, 1.0):
                break
        fs += [fs[-1]] * (len(times) - len(fs))
        F.append(fs)
    F = np.array(F)
    G = np.where((F > 0.05) & (F < 0.95), F, np.nan)
    slopes = []
    for g in G:
        ok = np.isfinite(g)
        if ok.sum() >= 3:
            slopes.append(np.polyfit(times[ok], obs.logit(g[ok]), 1)[0])
    slopes = np.array(slopes)
    from scipy import stats
    hw = stats.t.ppf(0.975, len(slopes) - 1) * slopes.std(ddof=1) / np.sqrt(len(slopes))
    return times, F, float(slopes.mean()), float(hw), float(np.mean(gaps))


def mixture(scene, equil, samples, every=100):
    t = scene.build(seed=1000)
    t.step(equil, DT)
    am, ar, A, P = [], [], [], []
    for _ in range(samples):
        t.step(every, DT)
        a, p, ct = t.areas(), t.perimeters(), t.cell_types
        am.append(a[ct == 1].mean())
        ar.append(a[ct == 0].mean())
        A.append(a)
        P.append(p)
    res, mut = scene.resident, scene.mutant
    s, se = obs.mixture_selection(am, ar, mut.a0, res.a0, res.lam)
    return s, se, obs.fit_c(np.concatenate(A), np.concatenate(P))


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--n0", type=int, default=400)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--time", type=float, default=60.0)
    ap.add_argument("--mix-samples", type=int, default=200)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    c0 = time.perf_counter()
    res = resident("fig5")
    mutants = {"a0_m = 0.9": (res.replace(a0=0.9), 0.1, "droplet"),
               "a0_m = 0.9, scattered": (res.replace(a0=0.9), 0.5, "scattered"),
               f"p0_m = {3.63 * 1.1:.3f}": (res.replace(p0=3.63 * 1.1), 0.5, "droplet")}
    n_steps = int(round(args.time / DT))
    rows, curves = [], {}
    for name, (mut, f0, geo) in mutants.items():
        sc = Invasion(n0=args.n0, resident=res, mutant=mut, f0=f0, geometry=geo,
                      growth=Growth(law="area", sampler="exact"))
        times, F, s_inv, hw, gap = invasion_slopes(sc, args.reps, n_steps)
        curves[name] = (times, F)
        s_mix, se_mix, c = mixture(NoGrowthMixture(n0=args.n0, resident=res, mutant=mut), 2000, args.mix_samples)
        d_a0, d_p0 = mut.a0 - res.a0, mut.p0 - res.p0
        s_mf = obs.mean_field_s(res.lam, res.gamma, c, d_a0, d_p0)
        s_mf_hex = obs.mean_field_s(res.lam, res.gamma, obs.hexagon_c(), d_a0, d_p0)
        rows.append((name, s_inv, hw, s_mix, se_mix, c, s_mf, s_mf_hex, gap))
        report.say(f"{name}: invasion {s_inv:+.4f} +- {hw:.4f} (area gap in it {gap:+.4f}); mixture {s_mix:+.4f} "
                   f"+- {se_mix:.4f}; mean field {s_mf:+.4f} (c = {c:.3f}), hexagon c {s_mf_hex:+.4f}")
    el = time.perf_counter() - c0
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    with open(out / "fig5_predictors.csv", "w") as fh:
        fh.write("mutant,s_invasion,ci95,s_mixture,se_mixture,c_fit,s_meanfield_fit_c,s_meanfield_hex_c,"
                 "area_gap_in_invasion\n")
        for r in rows:
            fh.write(",".join([r[0]] + [f"{x:.5f}" for x in r[1:]]) + "\n")
    lines = report.header("Fig. 5: invasion against the no-growth-mixture and mean-field predictions", args.command,
                          f"N0 = {args.n0}, resident p0 = 3.63 (paper convention, K = gamma = 1), area coupling, "
                          f"{args.reps} invasion replicates up to t = {args.time:g}, mixture {args.mix_samples} "
                          f"samples every 100 steps; {el:.0f} s.")
    lines += ["| mutant | s invasion (95 % CI) | s mixture (+- s.e.) | c fitted | s mean field (fitted c) | "
              "s mean field (hexagon c = 1.861) | lam (<a-a0>_m - <a-a0>_r) inside the invasion |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]:+.4f} +- {r[2]:.4f} | {r[3]:+.4f} +- {r[4]:.4f} | {r[5]:.3f} | "
                     f"{r[6]:+.4f} | {r[7]:+.4f} | {r[8]:+.4f} |")
    lines += ["", "![Fig. 5](fig5_predictors.png)"]
    report.write(out / "fig5_predictors.md", lines)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, len(curves), figsize=(5 * len(curves), 4))
    for ax, (name, (times, F)), r in zip(np.atleast_1d(axs), curves.items(), rows):
        for f in F:
            g = np.where((f > 0) & (f < 1), f, np.nan)
            ax.plot(times, obs.logit(g), color="0.5", lw=0.8)
        l0 = np.nanmean(obs.logit(np.clip(F[:, 0], 1e-9, 1 - 1e-9)))
        for s, lab, ls in ((r[1], "invasion fit", "-"), (r[3], "no-growth mixture", "--"),
                           (r[6], "mean field (fitted c)", ":")):
            ax.plot(times, l0 + s * times, ls, lw=2, label=f"{lab}: s = {s:+.3f}")
        ax.set_title(f"mutant {name}")
        ax.set_xlabel("time")
        ax.set_ylabel("ln(f / (1 - f))")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig5_predictors.png", dpi=120)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
