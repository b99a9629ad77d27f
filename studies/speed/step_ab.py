"""Step-loop speed of this checkout against a git revision, interleaved: the check every kernel change needs
(a refactor that is bitwise neutral can still cost time: a shared inline helper once cost the step loop 5 %).

    python -m studies.speed.step_ab --baseline-rev REV [--rounds 3] [--growth]

Each round runs, in fresh processes, the baseline (``git archive`` of REV, as cold_start.py does) and then this
checkout: a 100-cell two-type motile tissue (``--growth``: with the area-law birth and death), 200 warm-up
steps, then 7 blocks of 50 x ``step(50)``; per process the median over blocks of the wall and of
``Tissue.kernel_seconds`` per ``step(50)``.  Medians (min-max) over rounds.  Nothing else should run meanwhile.
Writes results/step_ab.md (with ``--growth``: results/step_ab_growth.md).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from studies import report
from studies.speed.cold_start import ROOT, export_rev
from tissue_env import cli

SCRIPT = "-m studies.speed.step_ab"

PROBE = r"""
import json, sys, time, numpy as np
from tissue_env.sim import CellType, Growth, Tissue
growth = sys.argv[1] == "1"
r0 = 0.02 if growth else 0.0
t = Tissue.random(100, types=[CellType(v0=0.1, p0=3.7, r0=r0), CellType(a0=0.8, v0=0.1, p0=3.7, r0=r0)],
                  fractions=[0.8, 0.2], seed=0)
dt = 0.01 if growth else 0.02
if growth:
    t.growth = Growth()
t.step(200, dt)
res = []
for _ in range(7):
    k0 = t.kernel_seconds
    c = time.perf_counter()
    for _ in range(50):
        t.step(50, dt)
    res.append(((time.perf_counter() - c) / 50, (t.kernel_seconds - k0) / 50))
w, k = np.median(np.array(res), axis=0)
print(json.dumps({"wall_us": w * 1e6, "kernel_us": k * 1e6}))
"""


def probe(pythonpath, growth):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(pythonpath)
    env["TISSUE_ENV_QUIET"] = "1"
    r = subprocess.run([sys.executable, "-c", PROBE, "1" if growth else "0"], env=env, cwd=tempfile.gettempdir(),
                       capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(f"probe failed ({pythonpath}): {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _fmt(xs):
    return f"{np.median(xs):.0f} ({min(xs):.0f}-{max(xs):.0f})"


def main(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--baseline-rev", required=True, help="the git revision to compare with")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--growth", action="store_true", help="with birth and death")
    args = cli.parse(ap, SCRIPT, argv)
    with tempfile.TemporaryDirectory() as tmp:
        base = export_rev(args.baseline_rev, Path(tmp) / "baseline")
        versions = {f"revision {args.baseline_rev}": base, "this checkout": ROOT}
        for path in versions.values():   # compile (and cache) both first: rounds time warm processes only
            probe(path, args.growth)
        got = {name: [] for name in versions}
        for _ in report.progress(range(args.rounds), "rounds", unit="round"):
            for name, path in versions.items():
                got[name].append(probe(path, args.growth))
    rows = [(name, _fmt([g["wall_us"] for g in gs]), _fmt([g["kernel_us"] for g in gs]),
             _fmt([g["wall_us"] - g["kernel_us"] for g in gs])) for name, gs in got.items()]
    lines = report.header(
        "Step loop: this checkout against a revision", args.command,
        f"100 cells, two motile types{', area-law growth (dt = 0.01)' if args.growth else ' (dt = 0.02)'}; "
        f"microseconds per step(50), median (min-max) over {args.rounds} interleaved rounds (each a fresh process "
        f"per version, itself the median of 7 blocks).")
    lines += report.table(["code", "step(50) wall", "in the compiled loop", "outside it"], rows)
    report.write(Path(args.out) / ("step_ab_growth.md" if args.growth else "step_ab.md"), lines, echo=True)


if __name__ == "__main__":
    main()
