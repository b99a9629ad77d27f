"""Paper Fig. 2: growth of a homogeneous tissue under three couplings.

    python -m studies.paper.fig2_growth [--n0 400] [--time 100] [--reps 5]

N(t) for no coupling (lam = 0, r0 = 0.05: pure demographic noise), area
coupling (lam = 1, r0 = 0, a0 = 0.8: N -> N0 / a0) and pressure coupling
(lam = 1, r0 = 0, a0 = 0.8, P_h = the mean pressure of the same tissue
without growth at N0, so N stays at N0), `reps` realizations each, solid
resident (p0 = 3.3), dt = 0.01; and the distribution of cell pressures in
the steady state of area coupling for solid (p0 = 3.3) and liquid
(p0 = 4.0) residents.  Writes results/fig2_growth.png, results/fig2_growth.csv
and results/fig2_growth.md (plateau means with their spread).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import Growth
from tissue_env.sim.growth import homeostatic_pressure
from tissue_env.sim.scenes import DT, HomogeneousGrowth, resident

SCRIPT = "-m studies.paper.fig2_growth"


def run(scene, seed, n_steps, every=100):
    t = scene.build(seed=seed)
    ns = [t.n]
    for _ in range(n_steps // every):
        t.step(every, DT)
        ns.append(t.n)
    return np.array(ns), t


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--n0", type=int, default=400)
    ap.add_argument("--time", type=float, default=100.0)
    ap.add_argument("--reps", type=int, default=5)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    n_steps = int(round(args.time / DT))
    c0 = time.perf_counter()
    cell = resident("solid", a0=0.8)
    # P_h: mean pressure without growth at N0 (growth.homeostatic_pressure)
    P_h = homeostatic_pressure(HomogeneousGrowth(n0=args.n0, cell=cell).build(seed=100))
    couplings = {
        "none (lam=0, r0=0.05)": HomogeneousGrowth(n0=args.n0, cell=resident("solid", lam=0.0, r0=0.05)),
        "area (a0=0.8)": HomogeneousGrowth(n0=args.n0, cell=cell, growth=Growth(law="area")),
        f"pressure (a0=0.8, P_h={P_h:.3f})": HomogeneousGrowth(n0=args.n0, cell=cell,
                                                              growth=Growth(law="pressure", P_h=P_h)),
    }
    times = np.arange(0, n_steps + 1, 100) * DT
    curves = {}
    last = {}
    for name, sc in couplings.items():
        curves[name] = []
        for r in report.progress(range(args.reps), f"coupling {name.split()[0]}"):
            ns, t = run(sc, r, n_steps)
            curves[name].append(ns)
            last[name] = t
        report.say(f"{name} final N: {[int(c[-1]) for c in curves[name]]}")
    pressures = {}
    for phase in report.progress(("solid", "liquid"), "steady-state pressures"):
        sc = HomogeneousGrowth(n0=args.n0, cell=resident(phase, a0=0.8), growth=Growth(law="area"))
        _, t = run(sc, 0, n_steps)
        pressures[phase] = t.pressures()
    el = time.perf_counter() - c0

    out = Path(args.out)
    out.mkdir(exist_ok=True)
    names = list(curves)
    with open(out / "fig2_growth.csv", "w") as fh:
        fh.write("time," + ",".join(f"{nm} rep{r}" for nm in names for r in range(args.reps)) + "\n")
        for k, tt in enumerate(times):
            fh.write(f"{tt:g}," + ",".join(str(int(curves[nm][r][k])) for nm in names for r in range(args.reps)) + "\n")
    half = len(times) // 2
    lines = report.header("Fig. 2: growth of a homogeneous tissue", args.command,
                          f"N0 = {args.n0}, {args.reps} realizations, t up to {args.time:g}, dt = 0.01; {el:.0f} s.")
    lines += ["| coupling | N over the second half (mean of realizations) | spread (sd of realization means) | "
              "N0 / a0 |", "|---|---|---|---|"]
    for nm in names:
        means = [c[half:].mean() for c in curves[nm]]
        lines.append(f"| {nm} | {np.mean(means):.1f} | {np.std(means, ddof=1):.1f} | "
                     f"{args.n0 / 0.8:.1f} |")
    lines += ["", "Pressure in the steady state of area coupling (a0 = 0.8): "
              + ", ".join(f"{ph}: mean {p.mean():.4f}, sd {p.std():.4f}" for ph, p in pressures.items()), "",
              "![Fig. 2](fig2_growth.png)"]
    report.write(out / "fig2_growth.md", lines)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for col, nm in zip(("C0", "C1", "C2"), names):
        for r, c in enumerate(curves[nm]):
            ax[0].plot(times, c, color=col, lw=1, alpha=0.8, label=nm if r == 0 else None)
    ax[0].axhline(args.n0 / 0.8, color="k", ls=":", lw=1, label="N0 / a0")
    ax[0].set_xlabel("time")
    ax[0].set_ylabel("N(t)")
    ax[0].legend(fontsize=8)
    for ph, p in pressures.items():
        ax[1].hist(p, bins=40, histtype="step", density=True, label=f"{ph} (p0 = {resident(ph).p0:g})")
    ax[1].set_xlabel("cell pressure P")
    ax[1].set_ylabel("density")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig2_growth.png", dpi=120)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
