"""Shape index and energy per cell against the cellGPU reference values.

    python -m studies.paper.compare_cellgpu [--equil 100000] [--avg 300000]

Reads tests/data/cellgpu_spv_n1024.csv (values from the cellGPU reference
code at matched units: N = 1024, box 32, v0 = 0.05, Dr = 1, dt = 0.01,
uniform random start, 1e5 steps of equilibration, averages over 3e5 steps
sampled every 100) and runs the same protocol here.
``--rows K`` runs only the first K rows of that file.  Writes
results/cellgpu_comparison.md.
"""
from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, Tissue

SCRIPT = "-m studies.paper.compare_cellgpu"
REF = Path(__file__).resolve().parents[2] / "tests" / "data" / "cellgpu_spv_n1024.csv"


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


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--equil", type=int, default=100000)
    ap.add_argument("--avg", type=int, default=300000)
    ap.add_argument("--rows", type=int, default=None, help="only the first ROWS reference rows (default: all)")
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    rows = []
    t0 = time.perf_counter()
    for r in report.progress(read_reference()[:args.rows], "reference rows", unit="row"):
        q, e = run(r["K"], r["gamma"], r["p0"], args.equil, args.avg)
        rows.append((r, q, e))
        report.say(f"K={r['K']:g} gamma={r['gamma']:g} p0={r['p0']:g}: q {q:.4f} (ref {r['q']:.4f}), "
                   f"e {e:.5g} (ref {r['E_per_cell']:.5g})")
    el = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    lines = report.header("Against the cellGPU reference (N = 1024)", args.command,
                          f"{args.equil} steps of equilibration from a uniform random start, averages over "
                          f"{args.avg} steps every 100, one seed; {el:.0f} s.")
    lines += report.table(["K", "gamma", "p0", "q here", "q cellGPU", "dq", "e/cell here", "e/cell cellGPU"],
                          [(f"{r['K']:g}", f"{r['gamma']:g}", f"{r['p0']:g}", f"{q:.4f}", f"{r['q']:.4f}",
                            f"{q - r['q']:+.4f}", f"{e:.3g}", f"{r['E_per_cell']:.3g}") for r, q, e in rows])
    report.write(out / "cellgpu_comparison.md", lines)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
