"""Speed-up of the sweep runner from 1 to 2 workers, local and Ray.  Not a test.

    python -m studies.speed.bench_sweep [--runs 16] [--time 100]

A slice of the Fig. 3 study (N0 = 1024 invasions to t = `time`, solid
resident, a0 x0.9 and neutral mutants) run four ways into fresh folders:
local pool with 1 and 2 workers, Ray (local, started here) with 1 and 2
CPUs.  Wall time includes starting the workers (and Ray).  Checks that all
four give the same results.  Writes results/bench_sweep.md.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from studies import report
from studies.paper.fig3_invasion import one_run
from studies.speed.throughput import cpu_ticks, load_note
from tissue_env import cli
from tissue_env.sweep import Run, run_sweep

SCRIPT = "-m studies.speed.bench_sweep"


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--time", type=float, default=100.0)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    runs = [Run(f"{m.replace(' ', '_')}_r{r}",
                dict(convention="paper", phase="solid", mutant=m, n0=1024, time=args.time), seed=r)
            for m in ("a0 x0.9", "neutral") for r in range(args.runs // 2)]
    load, ticks = os.getloadavg()[0], cpu_ticks()
    rows, tables = [], []
    for backend, workers in report.progress((("local", 1), ("local", 2), ("ray", 1), ("ray", 2)), "backends",
                                            unit="backend"):
        d = Path(tempfile.mkdtemp())
        c0 = time.perf_counter()
        if backend == "ray":
            import ray

            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            res = run_sweep(runs, one_run, d, backend="ray", progress=False)
            ray.shutdown()
        else:
            res = run_sweep(runs, one_run, d, workers=workers, progress=False)
        wall = time.perf_counter() - c0
        tables.append({k: v["result"]["f"] for k, v in res.items()})
        rows.append((backend, workers, wall))
        shutil.rmtree(d)
        report.say(f"{backend} {workers} {wall:.1f} s")
    same = all(t == tables[0] for t in tables)
    base = {b: w for b, n, w in rows if n == 1}
    lines = report.header(
        "Sweep runner: 1 and 2 workers, local and Ray", args.command,
        f"{load_note(load, os.getloadavg()[0], ticks, cpu_ticks())} {len(runs)} Fig. 3 invasions (N0 = 1024, "
        f"t = {args.time:g}), each run once per backend into a fresh folder; wall time includes starting workers "
        f"(and Ray). Identical results on all four: {same}.")
    lines += ["| backend | workers | wall time | speed-up over 1 worker |", "|---|---|---|---|"]
    for b, n, w in rows:
        lines.append(f"| {b} | {n} | {w:.1f} s | {base[b] / w:.2f} |")
    report.write(Path(args.out) / "bench_sweep.md", lines, echo=True)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
