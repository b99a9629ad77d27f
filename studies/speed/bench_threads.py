"""One thread against two, interleaved in one process on the same tissue.

    python -m studies.speed.bench_threads [--sizes 16384 65536] [--rounds 5]

bench_sim times each setting in its own process, minutes apart, which on
a shared machine mixes the threads' effect with the machine's drift.  Here
one equilibrated tissue alternates 1 and 2 threads block by block
(`rounds` pairs of ~6e6 cell-steps), and the speed-up is the median of the
per-pair ratios.  Nothing else runs.  Writes results/bench_threads.md.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, Tissue

SCRIPT = "-m studies.speed.bench_threads"


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[4096, 16384, 65536])
    ap.add_argument("--p0", type=float, nargs="+", default=[3.8, 4.0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--work", type=float, default=6e6)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    lines = report.header("One thread against two (interleaved)", args.command,
                          f"v0 = 0.05, Dr = 1, dt = 0.01, 1000 steps of equilibration; {args.rounds} pairs of blocks "
                          f"of ~{args.work:.0e} cell-steps, 1 thread then 2.")
    lines += ["| p0 | N | 1 thread (M cell-steps/s) | 2 threads | speed-up (median of pair ratios) | min | max |",
              "|---|---|---|---|---|---|---|"]
    for p0, n in report.progress([(p0, n) for p0 in args.p0 for n in args.sizes], "sizes", unit="tissue"):
        t = Tissue.random(n, types=[CellType(p0=p0)], seed=1)
        t.step(1000, 0.01)
        steps = max(10, int(args.work / n))
        one, two = [], []
        for _ in range(args.rounds):
            for th, out in ((1, one), (2, two)):
                t.threads = th
                t.step(5, 0.01)
                c = time.perf_counter()
                t.step(steps, 0.01)
                out.append(n * steps / (time.perf_counter() - c))
        r = np.array(two) / np.array(one)
        row = (f"| {p0} | {n} | {np.median(one) / 1e6:.2f} | {np.median(two) / 1e6:.2f} | {np.median(r):.2f} | "
               f"{r.min():.2f} | {r.max():.2f} |")
        report.say(row)
        lines.append(row)
    report.write(Path(args.out) / "bench_threads.md", lines)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
