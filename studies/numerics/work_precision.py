"""Work-precision: error against run time for every accuracy knob.

    python -m studies.numerics.work_precision [--part dt|active|sampler|predictors|size|all] [--workers 2] [--quick]

1. dt, deterministic (v0 = 0): 100 cells, p0 = 3.8, relaxation for 2 time
   units from one random start, dt from 0.1 to 1e-4 against dt = 1e-5:
   RMS position error (minimum image) and relative energy error.
2. dt, active (v0 = 0.05, Dr = 1): 256 cells, p0 = 3.8; MSD at lag 10 and
   the mean shape index after 20 time units, 4 replicates, against
   dt = 0.001; the sampling error (s.e. over replicates) is shown.
3. Event sampler: exact-within-step against per-step Bernoulli at dt =
   0.05 ... 0.005: the steady-state N of area coupling (N0 = 256, a0 = 0.8,
   expected N0 / a0 = 320; mean over t = 20-60, 3 replicates) and s of an
   a0 = 0.9 mutant (solid p0 = 3.3, N0 = 256, droplet f0 = 0.1, 8 replicates
   to t = 100).
4. Predictors of s for the solid a0 = 0.9 mutant, against the best full-
   invasion estimate (Fig. 3: N0 = 1024, 10 replicates, s = 0.0161): mean field
   (hexagon c; c fitted on a mixture), no-growth mixture at N = 64, 256, 1024
   and averaging windows of 5, 20, 80 samples (3 tissues each), invasions at
   N0 = 256 with 2, 5, 10 replicates and at N0 = 1024 with 2, 5 (subsets of the
   Fig. 3 runs).
5. Tissue size: q (p0 = 3.8, no growth) and s (as in 4) for N = 64 ... 4096.
Wall times exclude loading the compiled kernels (each worker warms up first);
they are single-process medians (parts 1-2) or sums over runs (3-5); the
load of each part is measured, not assumed (the 1-minute load average before
and after it).  Writes results/work_precision.md, .csv and .png.
"""
from __future__ import annotations

import functools
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, Growth, Tissue
from tissue_env.sim import observables as obs
from tissue_env.sim.scenes import Invasion, NoGrowthMixture, resident, run_invasion
from tissue_env.sweep import Run, backend_kwargs, run_sweep

SCRIPT = "-m studies.numerics.work_precision"
ROOT = Path(__file__).resolve().parents[2]
CT = CellType(a0=1.0, p0=3.8, K=1.0, gamma=1.0, v0=0.05, Dr=1.0)


@dataclass(frozen=True)
class Sweeps:
    """Where and how the parts run their sweeps (from the command line)."""

    runs: Path = ROOT / "runs" / "work_precision"
    workers: int = 2
    backend: dict = field(default_factory=dict)
    fig3_runs: Path = ROOT / "runs" / "fig3"

    def __call__(self, runs, fn, desc):
        return run_sweep(runs, fn, self.runs, workers=self.workers, desc=desc, **self.backend)


@functools.cache
def warm():
    """Load the compiled kernels once per worker process before any timer starts
    (the first call in a fresh process reads numba's cache: ~1 s)."""
    t = Invasion(n0=64).build(seed=0)
    t.step(20, 0.01)
    NoGrowthMixture(n0=64).build(seed=0).step(20, 0.01)


def min_image(d, L):
    return d - L * np.round(d / L)


# ------------------------------------------------------------------ part 1
def part_dt(quick):
    start = Tissue.random(100, types=[CT.replace(v0=0.0)], seed=0)
    T = 2.0

    def run(dt, reps=3):
        walls = []
        for _ in range(reps):
            t = start.copy()
            c0 = time.perf_counter()
            t.step(int(round(T / dt)), dt)
            walls.append(time.perf_counter() - c0)
        return t, float(np.median(walls))

    ref, ref_wall = run(1e-5, reps=1)
    rp, re = ref.positions, ref.energy()
    rows = []
    dts = [0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 5e-4, 2e-4, 1e-4] if not quick else [0.05, 0.01, 0.002]
    for dt in report.progress(dts, "dt, deterministic", unit="dt"):
        try:
            t, w = run(dt)
        except ValueError as e:
            rows.append(dict(part="dt", knob=f"dt={dt:g}", dt=dt, err_pos=math.nan, err_energy=math.nan,
                             wall_s=math.nan,
                             note="refused by the guard: " + str(e)[:60]))
            continue
        d = min_image(t.positions - rp, t.box)
        rows.append(dict(part="dt", knob=f"dt={dt:g}", dt=dt, err_pos=float(np.sqrt((d ** 2).sum(1).mean())),
                         err_energy=abs(t.energy() - re) / abs(re), wall_s=w, note=""))
        report.say(str(rows[-1]))
    return rows, {"reference_wall_s": ref_wall, "guard_dt": start.max_stable_dt()}


# ------------------------------------------------------------------ part 2
def active_run(cfg, seed):
    warm()
    dt = cfg["dt"]
    t = Tissue.random(256, types=[CT], seed=seed)
    c0 = time.perf_counter()
    t.step(int(round(10 / dt)), dt)  # equilibrate
    p0 = t.positions
    disp = np.zeros_like(p0)
    last = p0
    for _ in range(10):  # lag 10, accumulated in unit steps so the minimum image is safe
        t.step(int(round(1 / dt)), dt)
        p = t.positions
        disp += min_image(p - last, t.box)
        last = p
    return {"msd": float((disp ** 2).sum(1).mean()), "q": t.shape_index(), "wall_s": time.perf_counter() - c0}


def part_active(quick, sweep):
    dts = [0.05, 0.02, 0.01, 0.005, 0.002] if not quick else [0.02, 0.01]
    reps = 4
    runs = [Run(f"active_dt{dt:g}_r{r}", {"dt": dt}, seed=r) for dt in dts + [0.001] for r in range(reps)]
    res = sweep(runs, active_run, "active dt")
    get = lambda dt: [res[f"active_dt{dt:g}_r{r}"].get("result") for r in range(reps)]  # noqa: E731
    ref = get(0.001)
    msd_ref, q_ref = np.mean([x["msd"] for x in ref]), np.mean([x["q"] for x in ref])
    se_ref = np.std([x["msd"] for x in ref], ddof=1) / math.sqrt(reps)
    rows = []
    for dt in dts:
        x = get(dt)
        if any(y is None for y in x):
            err = next(res[f"active_dt{dt:g}_r{r}"]["error"] for r in range(reps) if x[r] is None)
            rows.append(dict(part="active", knob=f"dt={dt:g}", dt=dt, note="refused by the guard: " + err[:60]))
            continue
        m = np.array([y["msd"] for y in x])
        q = np.array([y["q"] for y in x])
        rows.append(dict(part="active", knob=f"dt={dt:g}", dt=dt, err_msd=abs(m.mean() - msd_ref) / msd_ref,
                         se_msd=math.hypot(m.std(ddof=1) / math.sqrt(reps), se_ref) / msd_ref,
                         err_q=abs(q.mean() - q_ref), se_q=q.std(ddof=1) / math.sqrt(reps),
                         wall_s=float(np.median([y["wall_s"] for y in x]))))
    return rows, {"msd_ref": msd_ref, "q_ref": q_ref}


# ------------------------------------------------------------------ part 3
def steady_n(cfg, seed):
    warm()
    dt = cfg["dt"]
    t = Tissue.random(256, types=[CT.replace(a0=0.8, p0=3.3)], seed=seed)
    t.growth = Growth(law="area", sampler=cfg["sampler"])
    c0 = time.perf_counter()
    t.step(int(round(20 / dt)), dt)
    ns = []
    for _ in range(40):
        t.step(int(round(1 / dt)), dt)
        ns.append(t.n)
    return {"n": float(np.mean(ns)), "wall_s": time.perf_counter() - c0}


def invasion_s(cfg, seed):
    warm()
    res = resident("solid")
    sc = Invasion(n0=cfg["n0"], resident=res, mutant=res.replace(a0=0.9), f0=0.1,
                  growth=Growth(law="area", sampler=cfg.get("sampler", "exact")))
    c0 = time.perf_counter()
    rec = run_invasion(sc.build(seed=seed), t_end=100.0, every=1.0, dt=cfg.get("dt", 0.01), substep=False)
    f = rec["f"]
    ok = (f > 0.02) & (f < 0.98)
    s = float(np.polyfit(rec["t"][ok], obs.logit(f[ok]), 1)[0]) if ok.sum() >= 5 else math.nan
    return {"s": s, "end": rec["end"], "wall_s": time.perf_counter() - c0}


def mean_se(v):
    v = np.asarray([x for x in v if np.isfinite(x)])
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def part_sampler(quick, sweep):
    dts = [0.05, 0.02, 0.01, 0.005] if not quick else [0.02, 0.01]
    runs = []
    for smp in ("exact", "bernoulli"):
        for dt in dts:
            runs += [Run(f"steadyN_{smp}_dt{dt:g}_r{r}", {"dt": dt, "sampler": smp}, seed=r) for r in range(3)]
    res_n = sweep(runs, steady_n, "sampler: steady N")
    runs2 = []
    for smp in ("exact", "bernoulli"):
        for dt in dts:
            runs2 += [Run(f"samplerS_{smp}_dt{dt:g}_r{r}", {"dt": dt, "sampler": smp, "n0": 256}, seed=r)
                      for r in range(8)]
    res_s = sweep(runs2, invasion_s, "sampler: s")
    rows = []
    for smp in ("exact", "bernoulli"):
        for dt in dts:
            xs = [res_n[f"steadyN_{smp}_dt{dt:g}_r{r}"] for r in range(3)]
            ss = [res_s[f"samplerS_{smp}_dt{dt:g}_r{r}"] for r in range(8)]
            if not all(x["ok"] for x in xs + ss):
                err = next(x["error"] for x in xs + ss if not x["ok"])
                rows.append(dict(part="sampler", knob=f"{smp} dt={dt:g}", dt=dt, note="refused: " + err[:60]))
                continue
            n_m, n_se = mean_se([x["result"]["n"] for x in xs])
            s_m, s_se = mean_se([x["result"]["s"] for x in ss])
            rows.append(dict(part="sampler", knob=f"{smp} dt={dt:g}", sampler=smp, dt=dt, n=n_m, se_n=n_se,
                             err_n=abs(n_m - 320) / 320, s=s_m, se_s=s_se,
                             wall_s=float(sum(x["result"]["wall_s"] for x in xs + ss)), note=""))
    return rows, {}


# ------------------------------------------------------------------ part 4, 5
def mixture_run(cfg, seed):
    warm()
    res = resident("solid")
    mut = res.replace(a0=0.9)
    c0 = time.perf_counter()
    t = NoGrowthMixture(n0=cfg["n"], resident=res, mutant=mut).build(seed=seed)
    t.step(1000, 0.01)
    ct = t.cell_types
    g, A, P = [], [], []
    for _ in range(cfg["samples"]):
        t.step(100, 0.01)
        a, p = t.areas(), t.perimeters()
        g.append((a[ct == 1].mean() - mut.a0) - (a[ct == 0].mean() - res.a0))
        A.append([a[ct == 0].mean(), a[ct == 1].mean()])
        P.append([p[ct == 0].mean(), p[ct == 1].mean()])
    A, P = np.mean(A, 0), np.mean(P, 0)
    return {"s": float(np.mean(g)), "c_between": float((P[1] - P[0]) / (A[1] - A[0])),
            "wall_s": time.perf_counter() - c0}


def q_run(cfg, seed):
    warm()
    c0 = time.perf_counter()
    t = Tissue.random(cfg["n"], types=[CT], seed=seed)
    t.step(2000, 0.01)
    q = []
    for _ in range(20):
        t.step(100, 0.01)
        q.append(t.shape_index())
    return {"q": float(np.mean(q)), "wall_s": time.perf_counter() - c0}


def fig3_runs(folder):
    out = []
    for p in sorted(Path(folder).glob("paper_solid_a0_x0.9_n1024_t100_r*.json")):
        x = json.loads(p.read_text())
        r = x["result"]
        f = np.array(r["f"])
        ok = (f > 0.02) & (f < 0.98)
        out.append((float(np.polyfit(np.array(r["t"])[ok], obs.logit(f[ok]), 1)[0]), r["wall_s"]))
    return out


def part_predictors(quick, sweep):
    best = fig3_runs(sweep.fig3_runs)
    if len(best) < 10:
        raise SystemExit("needs the Fig. 3 runs: python -m studies.paper.fig3_invasion")
    s_best = float(np.mean([s for s, _ in best]))
    rows = []
    sizes = [64, 256, 1024] if not quick else [64]
    windows = [5, 20, 80] if not quick else [5]
    runs = [Run(f"mix_n{n}_w{w}_r{r}", {"n": n, "samples": w}, seed=100 + r) for n in sizes for w in windows
            for r in range(3)]
    res = sweep(runs, mixture_run, "predictors: mixture")
    lam, gamma = 1.0, 1.0
    c0 = time.perf_counter()
    s_hex = obs.mean_field_s(lam, gamma, obs.hexagon_c(), d_a0=-0.1)
    t_hex = time.perf_counter() - c0
    rows.append(dict(part="predictors", knob="mean field, hexagon c", s=s_hex, err_s=abs(s_hex - s_best), wall_s=t_hex))
    for n in sizes:
        for w in windows:
            xs = [res[f"mix_n{n}_w{w}_r{r}"]["result"] for r in range(3)]
            s_m, s_se = mean_se([x["s"] for x in xs])
            wall = float(sum(x["wall_s"] for x in xs))
            rows.append(dict(part="predictors", knob=f"mixture N={n}, {w} samples", s=s_m, se_s=s_se,
                             err_s=abs(s_m - s_best), wall_s=wall, n=n, window=w))
            c_fit = float(np.mean([x["c_between"] for x in xs]))
            s_mf = obs.mean_field_s(lam, gamma, c_fit, d_a0=-0.1)
            rows.append(dict(part="predictors", knob=f"mean field, c fitted on mixture N={n}, {w} samples",
                             s=s_mf, err_s=abs(s_mf - s_best), wall_s=wall, n=n, window=w, c=c_fit))
    inv_runs = [Run(f"inv_n256_r{r}", {"n0": 256}, seed=200 + r) for r in range(10)]
    res_i = sweep(inv_runs, invasion_s, "predictors: invasions")
    s256 = [(res_i[f"inv_n256_r{r}"]["result"]["s"], res_i[f"inv_n256_r{r}"]["result"]["wall_s"]) for r in range(10)]
    for label, pool, ks in (("invasions N0=256", s256, (2, 5, 10)), ("invasions N0=1024", best, (2, 5))):
        for k in ks:
            # error of a k-replicate estimate: RMS over the disjoint groups of k runs in the pool
            groups = [pool[i:i + k] for i in range(0, len(pool) - k + 1, k)]
            errs = [np.mean([s for s, _ in g]) - s_best for g in groups]
            rows.append(dict(part="predictors", knob=f"{label}, {k} replicates",
                             s=float(np.mean([np.mean([s for s, _ in g]) for g in groups])),
                             err_s=float(np.sqrt(np.mean(np.square(errs)))),
                             wall_s=float(np.mean([sum(w for _, w in g) for g in groups]))))
    return rows, {"s_best": s_best}


def part_size(quick, sweep):
    sizes = [64, 256, 1024, 4096] if not quick else [64, 256]
    runs = [Run(f"q_n{n}_r{r}", {"n": n}, seed=r) for n in sizes for r in range(3)]
    res_q = sweep(runs, q_run, "size: q")
    inv = [Run(f"inv_n{n}_r{r}", {"n0": n}, seed=200 + r) for n in sizes if n != 1024
           for r in range(6 if n < 4096 else 4)]
    res_s = sweep(inv, invasion_s, "size: s")
    best = fig3_runs(sweep.fig3_runs)
    rows = []
    for n in sizes:
        q_m, q_se = mean_se([res_q[f"q_n{n}_r{r}"]["result"]["q"] for r in range(3)])
        if n == 1024:
            s_m, s_se = mean_se([s for s, _ in best])
            ws = float(np.mean([w for _, w in best]))
        else:
            xs = [res_s[f"inv_n{n}_r{r}"]["result"] for r in range(6 if n < 4096 else 4)]
            s_m, s_se = mean_se([x["s"] for x in xs])
            ws = float(np.mean([x["wall_s"] for x in xs]))
        rows.append(dict(part="size", knob=f"N={n}", n=n, q=q_m, se_q=q_se, s=s_m, se_s=s_se, wall_s=ws))
    return rows, {}


def plot(rows, path, meta):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 5, figsize=(26, 4.8))
    r = [x for x in rows if x["part"] == "dt" and np.isfinite(x.get("err_pos", np.nan))]
    if r:
        ax = axs[0]
        ax.loglog([x["wall_s"] for x in r], [x["err_pos"] for x in r], "o-", label="RMS position error")
        ax.loglog([x["wall_s"] for x in r], [x["err_energy"] for x in r], "s--", label="relative energy error")
        for x in r:
            ax.annotate(f"{x['dt']:g}", (x["wall_s"], x["err_pos"]), fontsize=7)
        ax.set_title("dt, deterministic (ref dt = 1e-5)")
        ax.set_xlabel("wall time [s]")
        ax.legend(fontsize=7)
    r = [x for x in rows if x["part"] == "active" and "err_msd" in x]
    if r:
        ax = axs[1]
        ax.errorbar([x["wall_s"] for x in r], [x["err_msd"] for x in r], yerr=[x["se_msd"] for x in r], fmt="o-",
                    label="|MSD(10) - ref| / ref (bars: sampling s.e.)")
        ax.errorbar([x["wall_s"] for x in r], [x["err_q"] for x in r], yerr=[x["se_q"] for x in r], fmt="s--",
                    label="|q - ref|")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1e-3)
        for x in r:
            ax.annotate(f"{x['dt']:g}", (x["wall_s"], x["err_msd"]), fontsize=7)
        ax.set_title("dt, active (ref dt = 0.001)")
        ax.set_xlabel("wall time per replicate [s]")
        ax.legend(fontsize=7)
    r = [x for x in rows if x["part"] == "sampler" and "n" in x]
    if r:
        ax = axs[2]
        for smp, m in (("exact", "o-"), ("bernoulli", "s--")):
            rr = [x for x in r if x["sampler"] == smp]
            ax.errorbar([x["wall_s"] for x in rr], [x["n"] for x in rr], yerr=[x["se_n"] for x in rr], fmt=m,
                        label=f"{smp}: steady N")
            for x in rr:
                ax.annotate(f"{x['dt']:g}", (x["wall_s"], x["n"]), fontsize=7)
        ax.axhline(320, color="0.5", lw=0.8)
        ax.set_xscale("log")
        ax.set_title("event sampler: steady N (expected 320)")
        ax.set_xlabel("wall time, all runs [s]")
        ax.legend(fontsize=7)
    r = [x for x in rows if x["part"] == "predictors"]
    if r:
        ax = axs[3]
        for x in r:
            mk = "o" if x["knob"].startswith("mixture") else ("^" if x["knob"].startswith("mean") else "s")
            ax.loglog(max(x["wall_s"], 1e-6), max(x["err_s"], 1e-5), mk, color="C0" if mk == "o" else
                      ("C1" if mk == "^" else "C2"))
        ax.set_title(f"predictors of s (ref: invasions, s = {meta.get('s_best', float('nan')):.4f})")
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("|s - s_ref|")
        ax.plot([], [], "o", color="C0", label="no-growth mixture (N, window)")
        ax.plot([], [], "^", color="C1", label="mean field")
        ax.plot([], [], "s", color="C2", label="full invasions (replicates)")
        ax.legend(fontsize=7)
    r = [x for x in rows if x["part"] == "size"]
    if r:
        ax = axs[4]
        ax.errorbar([x["n"] for x in r], [x["s"] for x in r], yerr=[x["se_s"] for x in r], fmt="o-",
                    label="s (a0 x0.9)")
        ax2 = ax.twinx()
        ax2.errorbar([x["n"] for x in r], [x["q"] for x in r], yerr=[x["se_q"] for x in r], fmt="s--", color="C3",
                     label="q (p0 = 3.8)")
        ax.set_xscale("log")
        ax.set_xlabel("N")
        ax.set_ylabel("s")
        ax2.set_ylabel("q", color="C3")
        ax.set_title("tissue size")
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def table(rows, part, cols):
    r = [x for x in rows if x["part"] == part]
    if not r:
        return []
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for x in r:
        cells = []
        for c in cols:
            v = x.get(c, "")
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        out.append("| " + " | ".join(cells) + " |")
    return out + [""]


def load_text(meta):
    """The measured load of each part, in words.

    :param meta: results/work_precision.json's ``meta`` (``<part>_load``: [before, after])
    :returns: e.g. ``"dt 0.41-0.52, size not recorded"``
    """
    out = []
    for p in ("dt", "active", "sampler", "predictors", "size"):
        got = meta.get(f"{p}_load")
        out.append(f"{p} {got[0]:.2f}-{got[1]:.2f}" if got else f"{p} not recorded (run before loads were kept)")
    return ", ".join(out)


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/work_precision")
    ap.add_argument("--part", choices=["dt", "active", "sampler", "predictors", "size", "all"], default="all")
    ap.add_argument("--quick", action="store_true")
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = Sweeps(runs=Path(args.runs), workers=args.workers, backend=backend_kwargs(args))
    path = out / "work_precision.json"
    saved = json.loads(path.read_text()) if path.exists() else {"rows": [], "meta": {}}
    parts = ["dt", "active", "sampler", "predictors", "size"] if args.part == "all" else [args.part]
    fns = {"dt": lambda: part_dt(args.quick), "active": lambda: part_active(args.quick, sweep),
           "sampler": lambda: part_sampler(args.quick, sweep),
           "predictors": lambda: part_predictors(args.quick, sweep),
           "size": lambda: part_size(args.quick, sweep)}
    for p in parts:
        c0, load0 = time.perf_counter(), os.getloadavg()[0]
        rows, meta = fns[p]()
        saved["rows"] = [r for r in saved["rows"] if r["part"] != p] + rows
        saved["meta"].update(meta)
        saved["meta"][f"{p}_seconds"] = time.perf_counter() - c0
        saved["meta"][f"{p}_load"] = [load0, os.getloadavg()[0]]
    path.write_text(json.dumps(saved, indent=1, default=float))
    rows, meta = saved["rows"], saved["meta"]
    lines = report.header("Work-precision: error against run time", args.command,
                          f"Parts are kept in results/work_precision.json, runs in {args.runs}/.  Load average "
                          "(1 min) before and after each part: " + load_text(meta) + ".  Setups, references and "
                          "sampling errors: the module's docstring (studies/numerics/work_precision.py).")
    lines += [f"## 1. dt, deterministic (v0 = 0, 100 cells, 2 time units; reference dt = 1e-5; guard's dt "
              f"{meta.get('guard_dt', float('nan')):.3g})", ""]
    lines += table(rows, "dt", ["knob", "err_pos", "err_energy", "wall_s", "note"])
    lines += [f"## 2. dt, active (v0 = 0.05; reference dt = 0.001: MSD(10) = {meta.get('msd_ref', float('nan')):.4f}, "
              f"q = {meta.get('q_ref', float('nan')):.4f})", ""]
    lines += table(rows, "active", ["knob", "err_msd", "se_msd", "err_q", "se_q", "wall_s", "note"])
    lines += ["## 3. Event sampler (steady N expected 320; s of a0 x0.9 at N0 = 256)", ""]
    lines += table(rows, "sampler", ["knob", "n", "se_n", "err_n", "s", "se_s", "wall_s", "note"])
    lines += [f"## 4. Predictors of s (reference: Fig. 3 invasions, s = {meta.get('s_best', float('nan')):.4f})", ""]
    lines += table(rows, "predictors", ["knob", "s", "se_s", "err_s", "wall_s", "c"])
    lines += ["## 5. Tissue size", ""]
    lines += table(rows, "size", ["knob", "q", "se_q", "s", "se_s", "wall_s"])
    lines += ["![work-precision](work_precision.png)", ""]
    report.write(out / "work_precision.md", lines, echo=True)
    plot(rows, out / "work_precision.png", meta)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
