"""Main job: a therapy episode on the built-in default scene, and what it did.

    python scripts/demo.py [--id tissue_env/Therapy-v0] [--dose 1.0 0.0] [--seed 0] [--out results/demo]

Default scene (``tissue_env/Therapy-v0``): 100 cells, solid-like resident
(p0 = 3.3), a droplet of 20 % mutants with a smaller preferred area
(a0 = 0.8, which invades), area-coupled birth and death; one control step is
1 time unit (100 mechanics steps), horizon 200.  Runs the same seed twice:
no therapy, then a constant dose (default: full "raise_a0", no "lower_p0"),
prints f(t), N(t) and the reward every 10 control steps and the outcome, and
writes a picture of the final tissue of the treated episode.
"""
import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import tissue_env  # noqa: F401  (registers the environments)


def episode(env_id, dose, seed, every=10):
    env = gym.make(env_id, render_mode="rgb_array")
    obs, info = env.reset(seed=seed)
    names = [t.name for t in env.unwrapped.config.therapies]
    action = np.asarray(dose, dtype=np.float32)
    print(f"  doses {dict(zip(names, action.tolist()))}")
    print(f"  {'step':>5s} {'time':>6s} {'f':>6s} {'N':>5s} {'reward':>8s}")
    ret, c0, k = 0.0, time.perf_counter(), 0
    while True:
        obs, r, term, trunc, info = env.step(action)
        ret += r
        k += 1
        if k % every == 0 or term or trunc:
            print(f"  {k:5d} {info['sim_time']:6.1f} {info['f']:6.3f} {info['n']:5d} {ret:8.3f}")
        if term or trunc:
            break
    el = time.perf_counter() - c0
    frame = env.render()
    env.close()
    print(f"  outcome: {info['reason']} after {k} control steps (t = {info['sim_time']:g}); return {ret:.3f}; "
          f"{info['births']} births, {info['deaths']} deaths, {info['rebuilds']} rebuilds; "
          f"{k / el:.0f} env steps/s")
    return info, frame


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--id", default="tissue_env/Therapy-v0")
    ap.add_argument("--dose", type=float, nargs="*", default=[1.0, 0.0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/demo")
    args = ap.parse_args()
    c0 = time.perf_counter()
    env = gym.make(args.id)
    env.reset(seed=args.seed)
    env.step(np.zeros(env.action_space.shape, np.float32))  # compiles, or loads the numba cache
    print(f"{args.id}: ready in {time.perf_counter() - c0:.1f} s")
    print("no therapy:")
    episode(args.id, np.zeros(len(args.dose)), args.seed)
    print("constant therapy:")
    info, frame = episode(args.id, args.dose, args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plt.imsave(out / "final_tissue.png", frame)
        print(f"wrote {out / 'final_tissue.png'} (blue resident, red mutant; bars: doses)")
    except ImportError:
        print("matplotlib not installed: no picture written")


if __name__ == "__main__":
    main()
