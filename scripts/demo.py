"""Main job (until the environments land): relax and run the default scene.

    python scripts/demo.py [--n 400] [--steps 5000] [--out results/demo]

Default scene: 400 cells, resident p0 = 3.8 with a 10 % mutant population of
smaller preferred area (a0 = 0.9), v0 = 0.05, Dr = 1, dt = 0.01.  Prints the
observables every 1000 steps and writes a picture of the tissue.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from tissue_env.sim import CellType, Tissue


def draw(t, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    colours = np.array([[0.55, 0.75, 0.95], [0.95, 0.45, 0.35], [0.5, 0.85, 0.5]])
    polys = t.polygons()
    ct = t.cell_types
    L = t.box
    fig, ax = plt.subplots(figsize=(6, 6 * L[1] / L[0]))
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            shifted = [p + np.array([sx, sy]) * L for p in polys]
            ax.add_collection(PolyCollection(shifted, facecolors=colours[ct % 3], edgecolors="k", linewidths=0.4))
    pos = t.positions
    ax.plot(pos[:, 0], pos[:, 1], "k.", ms=1.5)
    ax.set_xlim(0, L[0])
    ax.set_ylim(0, L[1])
    ax.set_aspect("equal")
    ax.set_title(f"n = {t.n}, q = {t.shape_index():.3f}, t = {t.time_steps * 0.01:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/demo")
    args = ap.parse_args()
    res = CellType(a0=1.0, p0=3.8)
    mut = CellType(a0=0.9, p0=3.8)
    t0 = time.perf_counter()
    t = Tissue.random(n=args.n, types=[res, mut], fractions=[0.9, 0.1], seed=args.seed)
    t.step(1, args.dt)  # compiles (or loads the numba cache)
    print(f"built and compiled in {time.perf_counter() - t0:.2f} s; dt_max from the guard = {t.max_stable_dt():.4f}")
    print(f"{'time':>6s} {'q':>7s} {'e/cell':>9s} {'<a>_res':>8s} {'<a>_mut':>8s} {'P_res':>8s} {'P_mut':>8s} "
          f"{'flips':>7s} {'rebuilds':>8s}")
    done = 0
    t_run = 0.0
    while done < args.steps:
        k = min(1000, args.steps - done)
        c = time.perf_counter()
        t.step(k, args.dt)
        t_run += time.perf_counter() - c
        done += k
        a, P, ct = t.areas(), t.pressures(), t.cell_types
        st = t.stats
        print(f"{t.time_steps * args.dt:6.1f} {t.shape_index():7.4f} {t.energy() / t.n:9.5f} {a[ct == 0].mean():8.4f} "
              f"{a[ct == 1].mean():8.4f} {P[ct == 0].mean():8.4f} {P[ct == 1].mean():8.4f} {st['flips']:7d} "
              f"{st['rebuilds']:8d}")
    print(f"{args.n * done / t_run / 1e6:.2f} million cell-steps/s over {done} steps")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    draw(t, out / "tissue.png")
    t.save(out / "tissue.npz")
    print(f"wrote {out / 'tissue.png'} and {out / 'tissue.npz'}")


if __name__ == "__main__":
    main()
