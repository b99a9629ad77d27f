"""Shape index and energy per cell against the cellGPU reference values.

    python scripts/compare_cellgpu.py [--equil 100000] [--avg 300000]

Reads tests/data/cellgpu_spv_n1024.csv (a copy of shared/reference/) (N = 1024, box 32, v0 = 0.05,
Dr = 1, dt = 0.01, uniform random start, 1e5 steps of equilibration, averages
over 3e5 steps sampled every 100) and runs the same protocol here.  Writes
results/cellgpu_comparison.md.
"""
import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

from tissue_env.sim import CellType, Tissue

REF = Path(__file__).resolve().parents[1] / "tests" / "data" / "cellgpu_spv_n1024.csv"


def read_reference(path=REF):
    lines = [ln for ln in open(path) if not ln.startswith("#")]
    return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(lines)]


def run(K, gamma, p0, equil, avg, seed=0, n=1024):
    t = Tissue.random(n, types=[CellType(K=K, gamma=gamma, p0=p0, v0=0.05, Dr=1.0)], seed=seed,
                      min_separation=0.0, lloyd=0)
    # the uniform start is stiffer than the guard allows at dt = 0.01 for a
    # few steps: take them with substeps, then the protocol's dt
    t.step(200, 0.01, substep=True)
    t.step(equil - 200, 0.01)
    q, e = [], []
    for _ in range(avg // 100):
        t.step(100, 0.01)
        q.append(t.shape_index())
        e.append(t.energy() / t.n)
    return float(np.mean(q)), float(np.mean(e))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--equil", type=int, default=100000)
    ap.add_argument("--avg", type=int, default=300000)
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    rows = []
    t0 = time.perf_counter()
    for r in read_reference():
        q, e = run(r["K"], r["gamma"], r["p0"], args.equil, args.avg)
        rows.append((r, q, e))
        print(f"K={r['K']:g} gamma={r['gamma']:g} p0={r['p0']:g}: q {q:.4f} (ref {r['q']:.4f}), "
              f"e {e:.5g} (ref {r['E_per_cell']:.5g})", flush=True)
    el = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    with open(out / "cellgpu_comparison.md", "w") as fh:
        fh.write("# Against the cellGPU reference (N = 1024)\n\n")
        fh.write(f"Command: `python scripts/compare_cellgpu.py {' '.join(sys.argv[1:])}`; {args.equil} steps of "
                 f"equilibration from a uniform random start, averages over {args.avg} steps every 100, one seed; "
                 f"{el:.0f} s.\n\n")
        fh.write("| K | gamma | p0 | q here | q cellGPU | dq | e/cell here | e/cell cellGPU |\n")
        fh.write("|---|---|---|---|---|---|---|---|\n")
        for r, q, e in rows:
            fh.write(f"| {r['K']:g} | {r['gamma']:g} | {r['p0']:g} | {q:.4f} | {r['q']:.4f} | {q - r['q']:+.4f} | "
                     f"{e:.3g} | {r['E_per_cell']:.3g} |\n")
    print(f"wrote {out / 'cellgpu_comparison.md'} ({el:.0f} s)")


if __name__ == "__main__":
    main()
