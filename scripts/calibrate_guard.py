"""Calibrate the step-size guard: local stiffness estimate vs power iteration.

    python scripts/calibrate_guard.py [--quick]     (writes results/guard_calibration.md)

For random, relaxed and hexagonal configurations over K, gamma and p0:
the Hessian's largest eigenvalue (power iteration), the guard's bulk
stiffness lambda_guard (Tissue.stiffness), and -- for a subset -- the
smallest dt (in units of 2/lambda_pow) at which 2000 Euler steps blow up.
The guard is right when its dt = 2/lambda_guard stays below the blow-up dt.
"""
import argparse
import itertools
import math
from pathlib import Path

import numpy as np

from tissue_env.sim import CellType, SimulationError, Tissue
from tissue_env.sim import dynamics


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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    scale = dynamics.GUARD_SCALE
    worst = math.inf
    lines = ["# Step-size guard calibration", "",
             f"Command: `python scripts/calibrate_guard.py{' --quick' if args.quick else ''}`; N = 256; "
             f"GUARD_SCALE = {scale}. lambda_pow: largest Hessian eigenvalue by power iteration; "
             "lambda_guard: Tissue.stiffness(); last column: smallest multiple of the guard's dt at which "
             "2000 Euler steps raise SimulationError (relaxed stiff cases only).", "",
             "| start | K | gamma | p0 | lambda_pow | lambda_guard | guard/pow | blow-up dt / guard dt |",
             "|---|---|---|---|---|---|---|---|"]
    print(f"GUARD_SCALE = {scale}")
    for start, K, g, p0 in configs(args.quick):
        t = build(start, K, g, p0)
        lam = t.hessian_lambda_max(iters=80)
        est = t.stiffness()[0]
        blow = ""
        if start == "relaxed" and (K >= 100 or g >= 100):
            dt_guard = 2.0 / est
            for f in (1, 1.5, 2, 3, 4, 6, 8, 12, 16, 32):
                tt = t.copy()
                try:
                    tt._advance(2000, f * dt_guard)
                except SimulationError:
                    blow = f"{f:g}"
                    worst = min(worst, f)
                    break
            else:
                blow = "> 32"
        print(f"{start:8s} {K:7g} {g:7g} {p0:4g} {lam:11.4g} {est:12.4g} {est / lam:9.3f} {blow:>20s}", flush=True)
        lines.append(f"| {start} | {K:g} | {g:g} | {p0:g} | {lam:.4g} | {est:.4g} | {est / lam:.3f} | {blow} |")
    print(f"smallest blow-up dt / guard dt: {worst:g}")
    lines += ["", f"Smallest blow-up dt / guard dt over the stiff relaxed cases: {worst:g}."]
    Path("results").mkdir(exist_ok=True)
    Path("results/guard_calibration.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
