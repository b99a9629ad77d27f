"""Speed of the SPV core: cell-steps per second, split by phase, threads,
compile time and memory.  Not a test.

    python -m studies.speed.bench_sim [--sizes 256 1024 4096 16384 65536] [--repeats 5] [--quick]

For each N and p0 in {3.8, 4.0} (v0 = 0.05, Dr = 1, dt = 0.01), a tissue is
equilibrated once and saved; each measurement runs in a fresh subprocess that
loads it, warms up, and times `repeats` blocks of steps (median reported).
Measured: single thread; 2 threads with numba's 'omp' and 'workqueue'
layers; the same with the other core kept busy by a spinning process; the
split of one step into force, topology check, flips, move and noise (kernels
timed one by one over the same steps); global rebuild cost; numba cold
compile (empty cache) and warm start (cached) of `import + Tissue.random(1024)
+ step(1)`; memory (state arrays per cell, and RSS growth per cell).
Writes results/bench_sim.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli

SCRIPT = "-m studies.speed.bench_sim"


def rss_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1])
    return 0


# --------------------------------------------------------------------- worker
def worker(args):
    from tissue_env.sim import Tissue
    from tissue_env.sim import triangulation as tg

    t = Tissue.load(args.state)
    t.threads = args.threads
    n = t.n
    if t.growth is not None:
        t.step(200, 0.01)  # growth changes n: size the blocks on the steady state
    steps = max(20, int(args.work / n))
    t.step(steps, 0.01)  # warm-up (and compile)
    times, flips, refined, rebuilds, events = [], [], [], [], []
    for _ in range(args.repeats):
        s0 = t.stats
        c = time.perf_counter()
        t.step(steps, 0.01)
        times.append(time.perf_counter() - c)
        s1 = t.stats
        flips.append(s1["flips"] - s0["flips"])
        events.append(s1.get("births", 0) + s1.get("deaths", 0) - s0.get("births", 0) - s0.get("deaths", 0))
        refined.append(s1["refined_steps"] - s0["refined_steps"])
        rebuilds.append(s1["rebuilds"] - s0["rebuilds"])
    med = float(np.median(times))
    out = {"n": n, "threads": args.threads, "steps": steps, "median_s": med, "us_per_step": med / steps * 1e6,
           "cell_steps_per_s": n * steps / med, "flips_per_step": float(np.mean(flips)) / steps,
           "refined_per_step": float(np.mean(refined)) / steps, "rebuilds": int(np.sum(rebuilds)),
           "events_per_step": float(np.mean(events)) / steps,
           "layer": None}
    if args.threads > 1:
        import numba
        out["layer"] = numba.threading_layer()
    if args.split:
        out["split"] = split_phases(t, steps)
        c = time.perf_counter()
        for _ in range(3):
            tg.build(t.positions, *t.box)
        out["rebuild_ms"] = (time.perf_counter() - c) / 3 * 1e3
        nbytes = sum(v.nbytes for v in vars(t).values() if isinstance(v, np.ndarray))
        out["state_bytes_per_cell"] = nbytes / n
    print(json.dumps(out))


def split_phases(t, steps):
    """Time the kernels of the step loop one by one (same order as run_steps).
    Each timing includes one Python-to-numba call (~1-3 us), which matters
    only at small N."""
    from tissue_env.sim import dynamics as dyn
    from tissue_env.sim import repair
    from tissue_env.sim import triangulation as tg
    from tissue_env.sim.codes import C_TOUCHED
    from tissue_env.sim.params import COL

    t._geometry()
    n = t.n
    Lx, Ly = t.box
    acc = {"force": 0.0, "move": 0.0, "noise": 0.0, "topology check": 0.0, "flips": 0.0}
    sq = np.sqrt(2.0 * t._table[:, COL["Dr"]] * 0.01)
    key = np.uint64(t._key)
    mf = 10 * n + 1000
    for s in range(steps):
        c0 = time.perf_counter()
        dyn._forces(t._records[0], t._records[1], n, t._table, True, None)
        c1 = time.perf_counter()
        dyn._move(t._records[0], t._records[1], n, t._table, 0.01, 1.0, True, 1.0, None)
        c2 = time.perf_counter()
        sp, bad = repair.circ_and_pretest(t._pos, t._tri, t._off, t._adj, 2 * n, Lx, Ly, t._dvec, t._stack)
        c3 = time.perf_counter()
        if sp:
            t._counts[C_TOUCHED] = 0
            tg.lawson(t._pos, t._tri, t._off, t._adj, t._cc, Lx, Ly, t._stack, sp, t._touched, t._counts, mf)
            repair.refresh_touched(t._pos, t._tri, t._off, 2 * n, Lx, Ly, t._dvec, t._touched, t._counts)
        c4 = time.perf_counter()
        dyn.noise(n, t._pol, t._ctype, sq, key, t._step + s)
        c5 = time.perf_counter()
        acc["force"] += c1 - c0
        acc["move"] += c2 - c1
        acc["topology check"] += c3 - c2
        acc["flips"] += c4 - c3
        acc["noise"] += c5 - c4
    return {k: v / steps / n * 1e9 for k, v in acc.items()}  # ns per cell-step


# --------------------------------------------------------------------- driver
def run_worker(state, threads, repeats, work, layer=None, split=False):
    env = dict(os.environ)
    if layer:
        env["NUMBA_THREADING_LAYER"] = layer
    cmd = [sys.executable, "-m", "studies.speed.bench_sim", "--worker", "--state", state,
           "--threads", str(threads), "--repeats", str(repeats), "--work", str(work)] + (["--split"] if split else [])
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        return {"failed": f"exit code {r.returncode}", "cell_steps_per_s": float("nan"), "us_per_step": float("nan")}
    return json.loads(r.stdout.strip().splitlines()[-1])


def startup(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    code = ("import time; c=time.perf_counter(); from tissue_env.sim import Tissue; "
            "t=Tissue.random(1024, seed=0); t.step(1, 0.01); print(time.perf_counter()-c)")
    c = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return time.perf_counter() - c, float(r.stdout.strip())


def rss_per_cell(n):
    code = ("import numpy as np; from studies.speed.bench_sim import rss_kib; "
            "from tissue_env.sim import Tissue; t=Tissue.random(64, seed=0); t.step(2, 0.01); a=rss_kib(); "
            f"t=Tissue.random({n}, seed=0); t.step(20, 0.01); print(rss_kib()-a)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(r.stdout.strip()) * 1024 / n


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 1024, 4096, 16384, 65536])
    ap.add_argument("--p0", type=float, nargs="+", default=[3.8, 4.0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--work", type=float, default=4e6, help="cell-steps per timed block")
    ap.add_argument("--equil", type=int, default=2000)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--state", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--split", action="store_true", help=argparse.SUPPRESS)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    if args.worker:
        return worker(args)

    from tissue_env.sim import CellType, Tissue

    tmp = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    lines = report.header("Benchmark of the SPV core", args.command,
                          "Nothing else ran during the measurements except the deliberate spinning process of the "
                          "'loaded' columns.",
                          f"Scene: one cell type, K = gamma = 1, v0 = 0.05, Dr = 1, dt = 0.01, after {args.equil} "
                          f"steps of equilibration from `Tissue.random`; median of {args.repeats} blocks of "
                          f"~{args.work:.0e} cell-steps, each in a fresh process after a warm-up block.")
    say = lambda s="": (print(s, flush=True), lines.append(s))  # noqa: E731
    results = {}
    for p0, n in report.progress([(p0, n) for p0 in args.p0 for n in args.sizes], "sizes", unit="tissue"):
        t = Tissue.random(n, types=[CellType(p0=p0)], seed=1)
        t.step(args.equil if n <= 16384 else args.equil // 2, 0.01)
        path = str(tmp / f"s_{n}_{p0}.npz")
        t.save(path)
        r1 = run_worker(path, 1, args.repeats, args.work, split=True)
        r2o = run_worker(path, 2, args.repeats, args.work, layer="omp")
        r2w = run_worker(path, 2, args.repeats, args.work, layer="workqueue")
        results[(p0, n)] = {"1": r1, "2omp": r2o, "2wq": r2w}
        report.say(f"{p0} {n} {r1['cell_steps_per_s']:.3g} {r2o['cell_steps_per_s']:.3g} "
                   f"{r2w['cell_steps_per_s']:.3g}")
    # growth: area-coupled birth and death at N0 = 1024 in steady state (a0 = 1, lam = 1, r0 = 0)
    from tissue_env.sim import Growth
    growth_rows = []
    for p0 in args.p0:
        t = Tissue.random(1024, types=[CellType(p0=p0, lam=1.0, r0=0.0)], seed=1)
        t.growth = Growth(law="area", sampler="exact")
        t.step(args.equil, 0.01)
        path = str(tmp / f"g_1024_{p0}.npz")
        t.save(path)
        rg = run_worker(path, 1, args.repeats, args.work)
        r0 = results[(p0, 1024)]["1"] if (p0, 1024) in results else None
        growth_rows.append((p0, rg, r0))
        report.say(f"growth {p0} {rg['cell_steps_per_s']:.3g}")
    # loaded: the other core spins
    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        for p0 in args.p0[:1]:
            for n in args.sizes:
                path = str(tmp / f"s_{n}_{p0}.npz")
                results[(p0, n)]["1L"] = run_worker(path, 1, args.repeats, args.work)
                results[(p0, n)]["2ompL"] = run_worker(path, 2, args.repeats, args.work, layer="omp")
                results[(p0, n)]["2wqL"] = run_worker(path, 2, args.repeats, args.work, layer="workqueue")
    finally:
        spin.kill()
    say("## Throughput (million cell-steps / s; median)")
    say()
    say("| p0 | N | us/step | 1 thread | 2 thr omp | 2 thr workqueue | speed-up (best 2 thr) | flips/step | "
        "refined steps/step | rebuilds |")
    say("|---|---|---|---|---|---|---|---|---|---|")
    for (p0, n), r in results.items():
        one = r["1"]["cell_steps_per_s"]
        best = np.nanmax([r["2omp"]["cell_steps_per_s"], r["2wq"]["cell_steps_per_s"]])
        say(f"| {p0} | {n} | {r['1']['us_per_step']:.1f} | {one / 1e6:.2f} | {r['2omp']['cell_steps_per_s'] / 1e6:.2f} "
            f"| {r['2wq']['cell_steps_per_s'] / 1e6:.2f} | {best / one:.2f} | {r['1']['flips_per_step']:.2f} | "
            f"{r['1']['refined_per_step']:.4f} | {r['1']['rebuilds']} |")
    say()
    say(f"## With the other core busy (p0 = {args.p0[0]}; million cell-steps / s)")
    say()
    say("| N | 1 thread | 2 thr omp | 2 thr workqueue |")
    say("|---|---|---|---|")
    for (_, n), r in results.items():
        if "1L" in r:
            say(f"| {n} | {r['1L']['cell_steps_per_s'] / 1e6:.2f} | {r['2ompL']['cell_steps_per_s'] / 1e6:.2f} | "
                f"{r['2wqL']['cell_steps_per_s'] / 1e6:.2f} |")
    say()
    say("## With area-coupled growth (N0 = 1024, a0 = 1, lam = 1, r0 = 0, exact sampler, steady state)")
    say()
    say("| p0 | N | million cell-steps/s | births+deaths per step | no growth | ratio no-growth / growth |")
    say("|---|---|---|---|---|---|")
    for p0, rg, r0 in growth_rows:
        base = r0["cell_steps_per_s"] if r0 else float("nan")
        say(f"| {p0} | {rg['n']} | {rg['cell_steps_per_s'] / 1e6:.2f} | {rg['events_per_step']:.2f} | "
            f"{base / 1e6:.2f} | {base / rg['cell_steps_per_s']:.2f} |")
    say()
    say("## Split of one step (ns per cell-step, single thread, kernels timed one by one)")
    say()
    keys = ["force", "topology check", "flips", "move", "noise"]
    say("| p0 | N | " + " | ".join(keys) + " | global rebuild (ms, once) |")
    say("|---|---|" + "---|" * (len(keys) + 1))
    for (p0, n), r in results.items():
        sp = r["1"]["split"]
        say(f"| {p0} | {n} | " + " | ".join(f"{sp[k]:.1f}" for k in keys) + f" | {r['1']['rebuild_ms']:.1f} |")
    say()
    cold = startup(str(tmp / "empty_cache"))
    warm = startup(str(tmp / "empty_cache"))
    say("## Compile and start-up")
    say()
    say("`import tissue_env.sim; Tissue.random(1024); step(1)` in a fresh process (seconds, whole process / "
        "after interpreter start):")
    say()
    say(f"- cold (empty numba cache, everything compiled): {cold[0]:.1f} / {cold[1]:.1f}")
    say(f"- warm (cache filled by the cold run): {warm[0]:.2f} / {warm[1]:.2f}")
    say()
    say("## Memory")
    say()
    n_big = max(args.sizes)
    r = results[(args.p0[0], n_big)]["1"]
    say(f"- state and work arrays of a Tissue (single thread): {r['state_bytes_per_cell']:.0f} bytes per cell")
    say(f"- resident memory growth for N = {n_big} (build, 20 steps): {rss_per_cell(n_big):.0f} bytes per cell")
    report.write(Path(args.out) / "bench_sim.md", lines)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
