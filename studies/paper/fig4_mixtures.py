"""Paper Fig. 4: area-perimeter distributions of 50-50 no-growth mixtures.

    python -m studies.paper.fig4_mixtures [--n 1024] [--equil 20] [--samples 100]

Solid (p0 = 3.3) and liquid (p0 = 4.0) residents; mutants a0_m = 0.9 and
p0_m = 1.1 p0_r (the paper's caption writes "p0_m = 0.9 vs p0_r = 1", which
cannot be meant literally: p0 sets the phase).  No growth code is built.  After
`equil` time units, every cell's (p, a) is sampled once per time unit.  For
each mixture: per-type mean area and perimeter, the mixture prediction
s = lam (<a_m> - a0_m - (<a_r> - a0_r)) with its standard error over samples,
and three estimates of the mean-field coefficient c = dp/da:
- within: least-squares slope of p on a inside each type (pooled over types
  after removing each type's mean);
- between: (<p_m> - <p_r>) / (<a_m> - <a_r>), the response the mean-field
  argument actually uses;
- hexagon: dp/da of a regular hexagon at a = 1 (the paper's c6 fit, a = p^2 / c6).
Both conventions (paper; cellGPU = K and gamma doubled) are tabulated, the
paper convention is plotted.  Writes results/fig4_mixtures.{md,csv,png}.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import observables as obs
from tissue_env.sim.scenes import DT, NoGrowthMixture, resident
from tissue_env.sweep import write_csv

SCRIPT = "-m studies.paper.fig4_mixtures"

C6 = 8 * np.sqrt(3)  # a = p^2 / c6 for a regular hexagon


def sample(scene, equil, samples, reps):
    """Per replicate (independent tissue): its per-sample arrays; per-type
    means are averaged within a replicate, so the standard error is over
    replicates (in the solid phase successive samples of one tissue are
    nearly identical, so a per-sample error would be far too small)."""
    A, P, am, ar, pm, pr, cts = [], [], [], [], [], [], []
    for r in range(reps):
        t = scene.build(seed=7 + r)
        t.step(int(round(equil / DT)), DT, substep=True)  # substep: cellGPU-convention liquids sit near the guard
        ct = t.cell_types
        a_m, a_r, p_m, p_r = [], [], [], []
        for _ in range(samples // reps):
            t.step(int(round(1 / DT)), DT, substep=True)
            a, p = t.areas(), t.perimeters()
            A.append(a)
            P.append(p)
            cts.append(ct)
            a_m.append(a[ct == 1].mean())
            a_r.append(a[ct == 0].mean())
            p_m.append(p[ct == 1].mean())
            p_r.append(p[ct == 0].mean())
        am.append(np.mean(a_m))
        ar.append(np.mean(a_r))
        pm.append(np.mean(p_m))
        pr.append(np.mean(p_r))
    return (np.concatenate(cts), np.concatenate(A), np.concatenate(P), np.array(am), np.array(ar), np.array(pm),
            np.array(pr))


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--equil", type=float, default=20.0)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--reps", type=int, default=5)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    c0 = time.perf_counter()
    rows, data = [], {}
    mixtures = [(conv, phase, mname) for conv in ("paper", "cellgpu") for phase in ("solid", "liquid")
                for mname in ("a0_m = 0.9", "p0_m = 1.1 p0_r")]
    for conv, phase, mname in report.progress(mixtures, "mixtures"):
        res = resident(phase)
        mut = res.replace(a0=0.9) if mname == "a0_m = 0.9" else res.replace(p0=1.1 * res.p0)
        ct, A, P, am, ar, pm, pr = sample(NoGrowthMixture(n0=args.n, resident=res, mutant=mut,
                                                          convention=conv), args.equil, args.samples,
                                           args.reps)
        s, se = obs.mixture_selection(am, ar, mut.a0, res.a0, res.lam)
        a_c = np.concatenate([A[ct == k] - A[ct == k].mean() for k in (0, 1)])
        p_c = np.concatenate([P[ct == k] - P[ct == k].mean() for k in (0, 1)])
        c_within = float(np.dot(a_c, p_c) / np.dot(a_c, a_c))
        c_between = float((pm.mean() - pr.mean()) / (am.mean() - ar.mean()))
        c_hex = obs.hexagon_c()
        g = res.gamma * (2 if conv == "cellgpu" else 1)
        d_a0, d_p0 = mut.a0 - res.a0, mut.p0 - res.p0
        mf = {k: obs.mean_field_s(res.lam, g, c, d_a0, d_p0)
              for k, c in (("within", c_within), ("between", c_between), ("hexagon", c_hex))}
        rows.append(dict(convention=conv, phase=phase, mutant=mname, a_r=ar.mean(), a_m=am.mean(),
                         p_r=pr.mean(), p_m=pm.mean(), s_mixture=s, se=se, c_within=c_within,
                         c_between=c_between, c_hexagon=c_hex, s_mf_within=mf["within"],
                         s_mf_between=mf["between"], s_mf_hexagon=mf["hexagon"]))
        data[(conv, phase, mname)] = (ct, A, P, res, mut)
        report.say(str(rows[-1]))
    el = time.perf_counter() - c0
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    hdr = list(rows[0])
    write_csv(rows, out / "fig4_mixtures.csv", hdr)
    lines = report.header("Fig. 4: area-perimeter distributions of 50-50 no-growth mixtures", args.command,
                          f"N = {args.n}, no growth, {args.reps} independent tissues, each equilibrated "
                          f"{args.equil:g} time units, then {args.samples // args.reps} samples one time unit apart; "
                          f"s.e. over tissues; {el:.0f} s.")
    lines += ["| convention | resident | mutant | <a_r> | <a_m> | <p_r> | <p_m> | s mixture (+- s.e.) | c within | "
              "c between | s MF (c within) | s MF (c between) | s MF (hexagon c = 1.861) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['convention']} | {r['phase']} | {r['mutant']} | {r['a_r']:.4f} | {r['a_m']:.4f} | "
                     f"{r['p_r']:.4f} | {r['p_m']:.4f} | {r['s_mixture']:+.4f} +- {r['se']:.4f} | "
                     f"{r['c_within']:.3f} | {r['c_between']:.3f} | {r['s_mf_within']:+.4f} | "
                     f"{r['s_mf_between']:+.4f} | {r['s_mf_hexagon']:+.4f} |")
    lines += ["", "![Fig. 4](fig4_mixtures.png)", ""]
    report.write(out / "fig4_mixtures.md", lines, echo=True)
    plot(data, out / "fig4_mixtures.png")


def plot(data, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(11, 9))
    for i, phase in enumerate(("solid", "liquid")):
        for j, mname in enumerate(("a0_m = 0.9", "p0_m = 1.1 p0_r")):
            ax = axs[i, j]
            ct, A, P, res, mut = data[("paper", phase, mname)]
            for k, col, lab, tp in ((0, "C0", "resident", res), (1, "C3", "mutant", mut)):
                a, p = A[ct == k], P[ct == k]
                ax.scatter(p, a, s=1, alpha=0.08, color=col, rasterized=True)
                ax.plot([p.mean()], [a.mean()], "o", color=col, mec="k", label=f"{lab} mean")
                if j == 0:
                    ax.axhline(tp.a0, ls="--", color=col, lw=1)
                else:
                    ax.axvline(tp.p0, ls="--", color=col, lw=1)
            pp = np.linspace(*np.percentile(P, [0.5, 99.5]), 50)
            ax.plot(pp, pp ** 2 / C6, "k-", lw=1, label="regular hexagon a = p^2 / c6")
            ax.set_ylim(*np.percentile(A, [0.2, 99.8]))
            ax.set_xlim(*np.percentile(P, [0.2, 99.8]))
            ax.set_xlabel("perimeter p")
            ax.set_ylabel("area a")
            ax.set_title(f"{phase} resident p0 = {res.p0:g}, mutant {mname}")
            ax.legend(fontsize=8, markerscale=1)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
