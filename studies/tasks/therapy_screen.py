"""Therapy screen: the selection coefficient s that the mean-field and
no-growth-mixture predictors give for each therapy of the default scene
alone at doses 0, 0.25, 0.5, 0.75, 1, against s measured in
``--screen-reps`` full invasions at that constant dose (slope of
ln(f / (1 - f)) over 0.02 < f < 0.98, to t = 100); each predictor's error
and run time.  Writes results/therapy_screen.{md,png}.

    python -m studies.tasks.therapy_screen [--screen-reps 10] [--workers 2]

Scene: n0 = 100, solid resident, a0 = 0.8 mutant, droplet f0 = 0.2, area
coupling; therapies raise_a0 (a0 + 0.4 dose) and lower_p0 (p0 - 0.4 dose),
selectivity 0.9.  Each invasion is a run of ``tissue_env.sweep``
(runs/screen/), so the screen resumes.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.envs import Therapy, preset
from tissue_env.sim.scenes import resident
from tissue_env.sweep import Run, backend_kwargs, run_sweep

SCRIPT = "-m studies.tasks.therapy_screen"
THERAPIES = (Therapy("raise_a0", {"a0": 0.4}, selectivity=0.9, cost=0.05),
             Therapy("lower_p0", {"p0": -0.4}, selectivity=0.9, cost=0.05))


def scene_config(name="solid_a0", **kw):
    return preset(resident=resident("solid"), mutant=resident("solid", a0=0.8), therapies=THERAPIES, **kw)


def screen_invasion(cfg_run, seed):
    from tissue_env.sim import Growth
    from tissue_env.sim.scenes import Invasion, run_invasion

    cfg = scene_config("solid_a0")
    r, m = cfg.cell_types(cfg_run["doses"])
    sc = Invasion(n0=cfg.n0, resident=r, mutant=m, f0=cfg.f0, growth=Growth(law="area", sampler="exact"))
    c0 = time.perf_counter()
    rec = run_invasion(sc.build(seed=seed), t_end=cfg_run["t_end"], every=1.0)
    return {"t": rec["t"], "f": rec["f"], "end": rec["end"], "wall_s": time.perf_counter() - c0}


def part_screen(args, out):
    import agents
    from tissue_env.sim import observables as obs_mod

    cfg = scene_config("solid_a0")
    levels = [0.0, 0.25, 0.5, 0.75, 1.0]
    points = []
    for j, th in enumerate(cfg.therapies):
        for lv in levels:
            d = [0.0] * len(cfg.therapies)
            d[j] = lv
            if lv == 0.0 and j > 0:
                continue
            points.append((th.name if lv > 0 else "none", lv, tuple(d)))
    runs = [Run(f"screen_{'_'.join(f'{x:g}' for x in d)}_r{r}", {"doses": list(d), "t_end": 100.0}, seed=500 + r)
            for _, _, d in points for r in range(args.screen_reps)]
    c0 = time.perf_counter()
    res = run_sweep(runs, screen_invasion, Path(args.runs), workers=args.workers, desc="screen invasions",
                    **backend_kwargs(args))
    # predictors
    mf = agents.MeanField(cfg, levels=5)
    mix = agents.MixturePredictor(cfg, levels=5, margin=0.1)
    t_mix = mix.sim_seconds / len(mix.grid)
    # the observed c: from a no-therapy episode's first observation
    from tissue_env.envs.therapy_env import TherapyEnv

    o, _ = TherapyEnv(cfg).reset(seed=0)
    c_obs = mf.c_from(o)
    rows = []
    for name, lv, d in points:
        gi = int(np.argmin(np.abs(mf.grid - np.array(d)).sum(1)))
        c2 = time.perf_counter()
        s_mf = float(mf.s_table(c_obs)[gi])
        s_hex = float(mf.s_table(obs_mod.hexagon_c())[gi])
        t_mf = time.perf_counter() - c2
        mi = int(np.argmin(np.abs(mix.grid - np.array(d)).sum(1)))
        slopes, walls = [], []
        for r in range(args.screen_reps):
            x = res[f"screen_{'_'.join(f'{v:g}' for v in d)}_r{r}"]["result"]
            t, f = np.array(x["t"]), np.array(x["f"])
            ok = (f > 0.02) & (f < 0.98)
            if ok.sum() >= 5:
                slopes.append(np.polyfit(t[ok], obs_mod.logit(f[ok]), 1)[0])
            walls.append(x["wall_s"])
        sl = np.array(slopes)
        rows.append(dict(therapy=name, dose=lv, s_inv=sl.mean() if len(sl) else math.nan,
                         se_inv=sl.std(ddof=1) / math.sqrt(len(sl)) if len(sl) > 1 else math.nan, n_fit=len(sl),
                         t_inv=float(np.sum(walls)), s_mix=float(mix.s_pred[mi]), se_mix=float(mix.s_se[mi]),
                         t_mix=t_mix, s_mf=s_mf, s_mf_hex=s_hex, t_mf=t_mf))
    el = time.perf_counter() - c0
    lines = report.header(
        "Therapy screen: predicted against measured selection", args.command,
        f"Default scene (n0 = 100, solid resident, a0 = 0.8 mutant, droplet f0 = 0.2); each therapy alone at "
        f"constant dose. Invasion: {args.screen_reps} replicates to t = 100 (an episode that ends before 5 records "
        f"with 0.02 < f < 0.98 gives no slope); mixture: 100 cells, 2 tissues x 20 samples (cached, so its time is "
        f"the first computation); mean field: observed c = {c_obs:.3f}, hexagon c = 1.861. {el:.0f} s.")
    lines += ["| therapy | dose | s invasions (+- s.e., n) | s mixture (+- s.e.) | s mean field (observed c) | "
             "s mean field (hexagon c) | time: invasions / mixture / mean field |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['therapy']} | {r['dose']:g} | {r['s_inv']:+.4f} +- {r['se_inv']:.4f} ({r['n_fit']}) | "
                     f"{r['s_mix']:+.4f} +- {r['se_mix']:.4f} | {r['s_mf']:+.4f} | {r['s_mf_hex']:+.4f} | "
                     f"{r['t_inv']:.1f} s / {r['t_mix']:.2f} s / {r['t_mf'] * 1e6:.0f} us |")
    ok = [r for r in rows if np.isfinite(r["s_inv"])]
    for key, nm in (("s_mix", "mixture"), ("s_mf", "mean field (observed c)"), ("s_mf_hex", "mean field (hexagon c)")):
        err = np.array([r[key] - r["s_inv"] for r in ok])
        sign = np.mean([np.sign(r[key]) == np.sign(r["s_inv"]) for r in ok])
        ratio = np.median([r[key] / r["s_inv"] for r in ok if abs(r["s_inv"]) > 0.005])
        lines.append(f"\n{nm}: RMS error {np.sqrt(np.mean(err ** 2)):.4f}, right sign {sign * 100:.0f} %, "
                     f"median ratio predicted / measured {ratio:.2f} (|s| > 0.005)")
    lines += ["", "![screen](therapy_screen.png)", ""]
    report.write(out / "therapy_screen.md", lines)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, th in zip(axs, cfg.therapies):
        rs = [r for r in rows if r["therapy"] in (th.name, "none")]
        x = [r["dose"] for r in rs]
        ax.errorbar(x, [r["s_inv"] for r in rs], yerr=[1.96 * r["se_inv"] for r in rs], fmt="ko-", label="invasions")
        ax.errorbar(x, [r["s_mix"] for r in rs], yerr=[1.96 * r["se_mix"] for r in rs], fmt="s--", label="mixture")
        ax.plot(x, [r["s_mf"] for r in rs], "^:", label="mean field (observed c)")
        ax.plot(x, [r["s_mf_hex"] for r in rs], "v:", label="mean field (hexagon c)")
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set_title(f"therapy {th.name}")
        ax.set_xlabel("dose")
    axs[0].set_ylabel("selection coefficient s")
    axs[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "therapy_screen.png", dpi=110)
    print("\n".join(lines))


def main(argv=None):
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/screen")
    ap.add_argument("--screen-reps", type=int, default=10)
    args = cli.parse(ap, SCRIPT, argv)
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    part_screen(args, out)


if __name__ == "__main__":
    main()
