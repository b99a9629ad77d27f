"""Shape index q = <p / sqrt(a)> against p0 (physics check of the SPV core).

    python -m studies.paper.shape_index [--n 400] [--equil 20000] [--avg 20000] [--seeds 3]

One cell type, K = gamma = 1, v0 = 0.05, Dr = 1, dt = 0.01.  After `equil`
steps, q is averaged over `avg` steps (sampled every 100) and over seeds;
the error is the standard error over seeds.  Expected (Bi et al., PRX 2016):
q stays near 3.81 in the solid-like regime (p0 below ~3.81) and follows p0
in the fluid regime.  Writes results/shape_index.md and .csv.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, Tissue

SCRIPT = "-m studies.paper.shape_index"

P0S = [3.3, 3.5, 3.6, 3.7, 3.75, 3.8, 3.85, 3.9, 4.0, 4.1, 4.2]


def measure(p0, n, equil, avg, seed, dt=0.01):
    t = Tissue.random(n, types=[CellType(p0=p0, v0=0.05, Dr=1.0)], seed=seed)
    t.step(equil, dt)
    qs = []
    for _ in range(avg // 100):
        t.step(100, dt)
        qs.append(t.shape_index())
    return float(np.mean(qs)), t.stats


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--equil", type=int, default=20000)
    ap.add_argument("--avg", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--p0", type=float, nargs="+", default=P0S, help="preferred perimeters (default: the table's)")
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    rows = []
    t0 = time.perf_counter()
    for p0 in report.progress(args.p0, "p0", unit="p0"):
        qs, refined = [], 0
        for s in range(args.seeds):
            q, st = measure(p0, args.n, args.equil, args.avg, seed=s)
            qs.append(q)
            refined += st["refined_steps"] + st["rebuilds"]
        qs = np.array(qs)
        err = qs.std(ddof=1) / np.sqrt(len(qs)) if len(qs) > 1 else float("nan")
        rows.append((p0, qs.mean(), err, refined))
        report.say(f"p0 = {p0:4.2f}  q = {qs.mean():.4f} +- {err:.4f}")
    el = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    with open(out / "shape_index.csv", "w") as fh:
        fh.write("p0,q,q_stderr,refined_or_rebuilt_steps\n")
        for r in rows:
            fh.write(f"{r[0]},{r[1]:.5f},{r[2]:.5f},{r[3]}\n")
    lines = report.header("Shape index against p0", args.command,
                          f"N = {args.n}, K = gamma = 1, v0 = 0.05, Dr = 1, dt = 0.01, {args.equil} steps of "
                          f"equilibration, q averaged over {args.avg} steps (every 100) and {args.seeds} seeds (error: "
                          f"standard error over seeds); {el:.0f} s in all.")
    lines += report.table(["p0", "q", "stderr", "refined or rebuilt steps"],
                          [(f"{r[0]:.2f}", f"{r[1]:.4f}", f"{r[2]:.4f}", r[3]) for r in rows])
    report.write(out / "shape_index.md", lines)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
