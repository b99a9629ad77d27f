"""Calibrate the step-size guard: local stiffness estimate vs power iteration.

    python -m studies.numerics.calibrate_guard [--quick]     (writes results/guard_calibration.md)

For random, relaxed and hexagonal configurations over K, gamma and p0:
the Hessian's largest eigenvalue (power iteration), the guard's bulk
stiffness lambda_guard (Tissue.stiffness), and -- for a subset -- the
smallest multiple of the guard's dt at which plain Euler fails.  The guard
is right when that multiple is above 1 and not far above (tight).
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, SimulationError, Tissue, dynamics

SCRIPT = "-m studies.numerics.calibrate_guard"


def configs(quick):
    Ks = [0.0, 1.0, 100.0] if quick else [0.0, 1.0, 10.0, 1000.0]
    gs = [0.0, 1.0, 100.0] if quick else [0.0, 1.0, 10.0, 1000.0]
    p0s = [2.5, 3.8, 6.0] if quick else [2.5, 3.3, 3.8, 4.2, 6.0]
    for start, K, g, p0 in itertools.product(["random", "lloyd0", "relaxed", "hex"], Ks, gs, p0s):
        if K == 0 and g == 0:
            continue
        yield start, K, g, p0


def build(start, K, g, p0, seed=3):
    ct = CellType(K=K, gamma=g, p0=p0, v0=0.0)
    if start == "hex":
        return Tissue.hexagonal(16, 16, types=[ct])
    if start == "lloyd0":
        return Tissue.random(256, types=[ct], seed=seed, lloyd=0)
    t = Tissue.random(256, types=[ct], seed=seed)
    if start == "relaxed":
        t.step(300, 0.5 * t.max_stable_dt())
    return t


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--limit", type=int, default=None, help="only the first LIMIT configurations (default: all)")
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    scale = dynamics.GUARD_SCALE
    worst = math.inf
    lines = report.header(
        "Step-size guard calibration", args.command,
        f"N = 256; GUARD_SCALE = {scale}. lambda_pow: largest Hessian eigenvalue by power iteration; "
        "lambda_guard: Tissue.stiffness(); last column (relaxed stiff cases): smallest multiple of the "
        "guard's dt at which plain Euler fails over the same time (needs refined substeps, blows up, or "
        "ends above twice the energy reached at the guard's dt). lambda_pow is unreliable where "
        "Voronoi edges are near zero length (the perimeter is not differentiable: huge spurious "
        "values, e.g. relaxed p0 = 6).")
    lines += ["| start | K | gamma | p0 | lambda_pow | lambda_guard | guard/pow | plain Euler fails at x guard dt |",
              "|---|---|---|---|---|---|---|---|"]
    report.say(f"GUARD_SCALE = {scale}")
    todo = list(configs(args.quick))[:args.limit]
    for start, K, g, p0 in report.progress(todo, "configurations", unit="config"):
        t = build(start, K, g, p0)
        lam = t.hessian_lambda_max(iters=80)
        est = t.stiffness()[0]
        blow = ""
        if start == "relaxed" and (K >= 100 or g >= 100):
            # plain Euler over the same time at f x the guard's dt: it has failed
            # once the run needs refined substeps or ends at over twice the energy
            dt_guard = 2.0 / est
            ref = t.copy()
            ref._advance(400, dt_guard)
            for f in (2, 4, 8, 16, 32):
                tt = t.copy()
                try:
                    tt._advance(max(1, 400 // f), f * dt_guard)
                    failed = tt.stats["refined_steps"] > 0 or tt.energy() > 2 * ref.energy()
                except SimulationError:
                    failed = True
                if failed:
                    blow = f"{f:g}"
                    worst = min(worst, f)
                    break
            else:
                blow = "> 32"
        report.say(f"{start:8s} {K:7g} {g:7g} {p0:4g} {lam:11.4g} {est:12.4g} {est / lam:9.3f} {blow:>20s}")
        lines.append(f"| {start} | {K:g} | {g:g} | {p0:g} | {lam:.4g} | {est:.4g} | {est / lam:.3f} | {blow} |")
    report.say(f"smallest failing multiple of the guard dt: {worst:g}")
    lines += ["", f"Smallest failing multiple of the guard's dt over the stiff relaxed cases: {worst:g}."]
    report.write(Path(args.out) / "guard_calibration.md", lines)

def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
