"""Benchmark of therapies: every agent x a suite of scenes x seeds, and a
therapy screen (predicted s against s measured in full invasions).

    python scripts/benchmark_therapies.py [--seeds 10] [--models models/ppo_default/final.zip ...]
        [--workers 2] [--part agents|screen|all] [--screen-reps 10]

Scenes (n0 = 100, droplet f0 = 0.2, area coupling, horizon 200 control steps
of 1 time unit; therapies raise_a0 (a0 + 0.4 dose) and lower_p0 (p0 - 0.4
dose), selectivity 0.9, cost 0.05 each):
  solid_a0       solid resident p0 = 3.3, mutant a0 = 0.8, both therapies (the default scene)
  solid_a0_single  the same with raise_a0 only
  liquid_a0      liquid resident p0 = 4.0, mutant a0 = 0.8, both therapies
  solid_p0       solid resident, mutant p0 = 3.63 (x1.1), both therapies
  liquid_p0      liquid resident, mutant p0 = 4.4 (x1.1), both therapies
Agents: no therapy, constant full dose of every therapy, threshold
(hysteresis 0.15 / 0.05 on the first therapy), mean field (margin 0.1,
observed c), no-growth mixture (margin 0.1; 5 dose levels per therapy, 100
cells, cached), and each SB3 model given with --models (run on the scenes
whose spaces match the scene it was trained on).  Per agent and scene:
mean return (+- s.e.), extinction probability with a 95 % Wilson interval,
mean time to extinction (extinct episodes), final f, cumulative dose
(sum of doses x control interval), wall time per episode.  Each episode is
one run of the sweep runner (results/benchmark_runs/), so the benchmark
resumes.

Therapy screen (default scene): for each therapy alone at doses 0, 0.25,
0.5, 0.75, 1: s predicted by the mean field (observed c, and hexagon c), by
the no-growth mixture (100 cells), and s measured in `--screen-reps` full
invasions at that constant dose (slope of ln(f/(1-f)) over 0.02 < f < 0.98,
to t = 100); the error of each predictor against the invasions and its run
time.  Writes results/benchmark_therapies.{md,csv}, results/benchmark_traces.png,
results/therapy_screen.{md,png}.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from tissue_env.envs import Therapy, preset
from tissue_env.sim.scenes import resident
from tissue_env.sweep import Run, add_arguments, backend_kwargs, run_sweep, write_csv

THERAPIES = {"raise_a0": Therapy("raise_a0", {"a0": 0.4}, selectivity=0.9, cost=0.05),
             "lower_p0": Therapy("lower_p0", {"p0": -0.4}, selectivity=0.9, cost=0.05)}
SCENES = {
    "solid_a0": dict(resident=("solid", {}), mutant=("solid", {"a0": 0.8}), therapies=("raise_a0", "lower_p0")),
    "solid_a0_single": dict(resident=("solid", {}), mutant=("solid", {"a0": 0.8}), therapies=("raise_a0",)),
    "liquid_a0": dict(resident=("liquid", {}), mutant=("liquid", {"a0": 0.8}), therapies=("raise_a0", "lower_p0")),
    "solid_p0": dict(resident=("solid", {}), mutant=("solid", {"p0": 3.63}), therapies=("raise_a0", "lower_p0")),
    "liquid_p0": dict(resident=("liquid", {}), mutant=("liquid", {"p0": 4.4}), therapies=("raise_a0", "lower_p0")),
}
SCRIPTED = ("no_therapy", "constant", "threshold", "mean_field", "mixture")


def scene_config(name, **kw):
    sc = SCENES[name]
    return preset(resident=resident(sc["resident"][0], **sc["resident"][1]),
                  mutant=resident(sc["mutant"][0], **sc["mutant"][1]),
                  therapies=tuple(THERAPIES[t] for t in sc["therapies"]), **kw)


def make_agent(spec, cfg):
    import agents

    if spec["kind"] == "sb3":
        return agents.load_sb3(spec["path"])
    name = spec["name"]
    if name == "threshold":
        return agents.Threshold(cfg, f_on=0.15, f_off=0.05)
    return agents.SCRIPTED[name](cfg)


def episode(cfg_run, seed):
    """One episode: agent spec + scene name -> return, outcome, traces."""
    from tissue_env.envs.therapy_env import TherapyEnv

    cfg = scene_config(cfg_run["scene"], action=cfg_run["action"])
    agent = make_agent(cfg_run["agent"], cfg)
    env = TherapyEnv(cfg)
    c0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    f, doses, ret, state, start = [info["f"]], [], 0.0, None, True
    while True:
        a, state = agent.predict(obs, state, np.array([start]), deterministic=True)
        start = False
        obs, r, term, trunc, info = env.step(a)
        ret += r
        f.append(info["f"])
        doses.append(info["doses"].tolist())
        if term or trunc:
            break
    return {"return": ret, "reason": info["reason"], "steps": info["control_step"], "sim_time": info["sim_time"],
            "final_f": info["f"], "cum_dose": float(np.sum(doses) * cfg.control_interval), "f": f, "doses": doses,
            "wall_s": time.perf_counter() - c0}


def wilson(k, n, z=1.96):
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def agent_specs(models):
    specs = [(n, {"kind": "scripted", "name": n}, "box") for n in SCRIPTED]
    import json

    for m in models:
        meta = json.loads(Path(m).with_suffix(".json").read_text())
        import gymnasium as gym

        import tissue_env  # noqa: F401

        action = gym.spec(meta["env"]).kwargs.get("preset", "")
        action = {"tissue_env/TherapySymmetric-v0": "symmetric", "tissue_env/TherapyImage-v0": "symmetric",
                  "tissue_env/TherapyDiscrete-v0": "discrete"}.get(action, "box")
        import agents

        k = int(agents.load_sb3(m).action_space.shape[0])  # a model acts only on scenes with its action size
        specs.append((f"{meta['algo']} ({Path(m).parent.name}, {meta['timesteps']} steps)",
                      {"kind": "sb3", "path": str(m), "n_therapies": k}, action))
    return specs


def part_agents(args, out):
    specs = agent_specs(args.models)
    runs = []
    for scene in SCENES:
        k = len(SCENES[scene]["therapies"])
        for label, spec, action in specs:
            if spec["kind"] == "sb3" and spec["n_therapies"] != k:
                continue  # a model only acts on spaces like those it was trained on
            for s in range(args.seeds):
                key = f"{scene}__{label.split(' ')[0]}_{Path(spec.get('path', spec.get('name'))).parent.name}__{s}"
                key = "".join(ch if ch.isalnum() or ch in "_.-=+" else "_" for ch in key)
                runs.append(Run(key, {"scene": scene, "agent": spec, "action": action, "label": label}, seed=1000 + s))
    res = run_sweep(runs, episode, out / "benchmark_runs", workers=args.workers, desc="therapy episodes", **backend_kwargs(args))
    rows, traces = [], {}
    for scene in SCENES:
        for label, spec, action in specs:
            eps = [res[r.key] for r in runs if r.config["scene"] == scene and r.config["label"] == label]
            if not eps:
                continue
            bad = [e for e in eps if not e["ok"]]
            if bad:
                raise SystemExit(f"{scene} / {label}: {bad[0]['error']}")
            e = [x["result"] for x in eps]
            ret = np.array([x["return"] for x in e])
            ext = [x for x in e if x["reason"] == "extinct"]
            lo, hi = wilson(len(ext), len(e))
            rows.append(dict(scene=scene, agent=label, episodes=len(e), mean_return=ret.mean(),
                             se_return=ret.std(ddof=1) / math.sqrt(len(ret)) if len(ret) > 1 else math.nan,
                             p_extinct=len(ext) / len(e), p_lo=lo, p_hi=hi,
                             t_extinct=float(np.mean([x["sim_time"] for x in ext])) if ext else math.nan,
                             final_f=float(np.mean([x["final_f"] for x in e])),
                             cum_dose=float(np.mean([x["cum_dose"] for x in e])),
                             wall_s=float(np.mean([x["wall_s"] for x in e])),
                             fixed=sum(x["reason"] == "fixed" for x in e)))
            traces[(scene, label)] = e
    hdr = list(rows[0])
    write_csv(rows, out / "benchmark_therapies.csv", hdr)
    lines = ["# Benchmark of therapies", "",
             f"Command: `python scripts/benchmark_therapies.py {' '.join(sys.argv[1:])}`; {args.seeds} seeds per agent "
             f"and scene (seeds 1000...), scenes and agents as in the script's docstring; wall time per episode "
             f"with 2 worker processes on the 2-core VM.", "",
             "| scene | agent | mean return (+- s.e.) | P(extinct) [95 % CI] | fixed | time to extinction | final f | "
             "cumulative dose | wall s / episode |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['agent']} | {r['mean_return']:+.2f} +- {r['se_return']:.2f} | "
                     f"{r['p_extinct']:.2f} [{r['p_lo']:.2f}, {r['p_hi']:.2f}] | {r['fixed']} | "
                     f"{r['t_extinct']:.0f} | {r['final_f']:.3f} | {r['cum_dose']:.0f} | {r['wall_s']:.2f} |")
    lines += ["", "![traces](benchmark_traces.png)", ""]
    (out / "benchmark_therapies.md").write_text("\n".join(lines) + "\n")
    plot_traces(traces, [lab for lab, _, _ in specs], out / "benchmark_traces.png")
    print("\n".join(lines))


def plot_traces(traces, labels, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, len(labels), figsize=(3.6 * len(labels), 6), sharey="row", sharex=True)
    for j, lab in enumerate(labels):
        e = traces.get(("solid_a0", lab), [])
        for x in e:
            t = np.arange(len(x["f"]))
            axs[0, j].plot(t, x["f"], lw=0.8, alpha=0.7)
            d = np.array(x["doses"])
            axs[1, j].plot(t[1:], d[:, 0], lw=0.8, alpha=0.7, color="C2")
            if d.shape[1] > 1:
                axs[1, j].plot(t[1:], d[:, 1], lw=0.8, alpha=0.7, color="C4", ls="--")
        axs[0, j].set_title(lab, fontsize=8)
        axs[1, j].set_xlabel("time")
    axs[0, 0].set_ylabel("mutant fraction f")
    axs[1, 0].set_ylabel("dose (solid: raise_a0, dashed: lower_p0)")
    fig.suptitle("Default scene (solid resident, a0 = 0.8 mutant): f(t) and doses per episode")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


# ------------------------------------------------------------------ screen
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
    res = run_sweep(runs, screen_invasion, out / "screen_runs", workers=args.workers, desc="screen invasions", **backend_kwargs(args))
    # predictors
    mf = agents.MeanField(cfg, levels=5)
    c1 = time.perf_counter()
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
    lines = ["# Therapy screen: predicted against measured selection", "",
             f"Command: `python scripts/benchmark_therapies.py {' '.join(sys.argv[1:])}`; default scene (n0 = 100, "
             f"solid resident, a0 = 0.8 mutant, droplet f0 = 0.2); each therapy alone at constant dose. Invasion: "
             f"{args.screen_reps} replicates to t = 100 (an episode that ends before 5 records with 0.02 < f < 0.98 "
             f"gives no slope); mixture: 100 cells, 2 tissues x 20 samples (cached, so its time is the first "
             f"computation); mean field: observed c = {c_obs:.3f}, hexagon c = 1.861. {el:.0f} s.", "",
             "| therapy | dose | s invasions (+- s.e., n) | s mixture (+- s.e.) | s mean field (observed c) | "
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
    (out / "therapy_screen.md").write_text("\n".join(lines) + "\n")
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


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--models", nargs="*", default=[])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--part", choices=["agents", "screen", "all"], default="all")
    ap.add_argument("--screen-reps", type=int, default=10)
    ap.add_argument("--out", default="results")
    add_arguments(ap)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    if args.part in ("screen", "all"):
        part_screen(args, out)
    if args.part in ("agents", "all"):
        part_agents(args, out)


if __name__ == "__main__":
    main()
