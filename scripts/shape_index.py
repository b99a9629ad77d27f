"""Shape index q = <p / sqrt(a)> against p0 (physics check of the SPV core).

    python scripts/shape_index.py [--n 400] [--equil 20000] [--avg 20000] [--seeds 3]

One cell type, K = gamma = 1, v0 = 0.05, Dr = 1, dt = 0.01.  After `equil`
steps, q is averaged over `avg` steps (sampled every 100) and over seeds;
the error is the standard error over seeds.  Expected (Bi et al., PRX 2016):
q stays near 3.81 in the solid-like regime (p0 below ~3.81) and follows p0
in the fluid regime.  Writes results/shape_index.md and .csv.
"""
import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from tissue_env.sim import CellType, Tissue

P0S = [3.3, 3.5, 3.6, 3.7, 3.75, 3.8, 3.85, 3.9, 4.0, 4.1, 4.2]


def measure(p0, n, equil, avg, seed, dt=0.01):
    t = Tissue.random(n, types=[CellType(p0=p0, v0=0.05, Dr=1.0)], seed=seed)
    t.step(equil, dt)
    qs = []
    for _ in range(avg // 100):
        t.step(100, dt)
        qs.append(t.shape_index())
    return float(np.mean(qs)), t.stats


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--equil", type=int, default=20000)
    ap.add_argument("--avg", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    rows = []
    t0 = time.perf_counter()
    for p0 in P0S:
        qs, refined = [], 0
        for s in range(args.seeds):
            q, st = measure(p0, args.n, args.equil, args.avg, seed=s)
            qs.append(q)
            refined += st["refined_steps"] + st["rebuilds"]
        qs = np.array(qs)
        err = qs.std(ddof=1) / np.sqrt(len(qs)) if len(qs) > 1 else float("nan")
        rows.append((p0, qs.mean(), err, refined))
        print(f"p0 = {p0:4.2f}  q = {qs.mean():.4f} +- {err:.4f}", flush=True)
    el = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    with open(out / "shape_index.csv", "w") as fh:
        fh.write("p0,q,q_stderr,refined_or_rebuilt_steps\n")
        for r in rows:
            fh.write(f"{r[0]},{r[1]:.5f},{r[2]:.5f},{r[3]}\n")
    cmd = "python scripts/shape_index.py " + " ".join(sys.argv[1:])
    with open(out / "shape_index.md", "w") as fh:
        fh.write("# Shape index against p0\n\n")
        fh.write(f"Command: `{cmd.strip()}`  \n")
        fh.write(f"N = {args.n}, K = gamma = 1, v0 = 0.05, Dr = 1, dt = 0.01, {args.equil} steps of equilibration, "
                 f"q averaged over {args.avg} steps (every 100) and {args.seeds} seeds (error: standard error over "
                 f"seeds). Machine: {platform.machine()}, {platform.python_version()}; {el:.0f} s in all.\n\n")
        fh.write("| p0 | q | stderr | refined or rebuilt steps |\n|---|---|---|---|\n")
        for r in rows:
            fh.write(f"| {r[0]:.2f} | {r[1]:.4f} | {r[2]:.4f} | {r[3]} |\n")
    print(f"wrote {out / 'shape_index.md'} ({el:.0f} s)")


if __name__ == "__main__":
    main()
