"""Speed of the therapy environment: env steps per second and reset time.
Not a test.

    python scripts/bench_env.py [--steps 400] [--repeats 5] [--ids tissue_env/Therapy-v0 ...]

For each id (default scene: about 100 cells, one control step = 1 time
unit = 100 mechanics steps, growth on): env steps per second of a single
env and of `gymnasium.make_vec` with 2 envs in "sync", "async" and the
native threaded mode (steps of the vector env x 2 = env steps), interleaved
round by round; the same with random actions, episode ends and resets
included; and `reset()` time.  Nothing else should run on the machine meanwhile; the output says
what ran and the load average before it started.  Writes results/bench_env.md.
"""
import argparse
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import tissue_env  # noqa: F401
from bench_sim import cpu_name  # scripts/ is on the path when run as a script


NEUTRAL = dict(horizon=10 ** 6, f_max=1.0)  # throughput blocks: no episode ends, no resets


class Block:
    """One way of stepping the env, created once; .run(k) times k env steps."""

    def __init__(self, env_id, mode, n_envs, seed=0, **kw):
        self.mode, self.n = mode, n_envs
        if mode == "single":
            self.env = gym.make(env_id, **kw)
        else:
            self.env = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode=mode, **kw)
        self.env.reset(seed=seed)
        self.env.action_space.seed(seed)
        self.dose = np.tile(np.array([0.5, 0.0], np.float32), (n_envs, 1)) if mode != "single" else \
            np.array([0.5, 0.0], np.float32)  # raise_a0 0.5: a0_m = 1.0, a neutral mutant
        self.run(10)

    def run(self, k, random=False):
        env = self.env
        c = time.perf_counter()
        for _ in range(k // self.n):
            a = env.action_space.sample() if random else self.dose
            obs, r, term, trunc, info = env.step(a)
            if self.mode == "single" and (term or trunc):
                env.reset()
        return (k // self.n) * self.n / (time.perf_counter() - c)

    def close(self):
        self.env.close()


def python_share(env_id, steps):
    """Time per env step and the part of it outside the compiled kernels
    (those release the GIL; the rest is Python holding it)."""
    import tissue_env.sim.mechanics as M
    import tissue_env.sim.tissue as T

    env = gym.make(env_id, **NEUTRAL).unwrapped
    env.reset(seed=0)
    a = np.array([0.5, 0.0], np.float32)
    for _ in range(20):
        env.step(a)
    acc = [0.0]
    saved = []
    for mod, name in ((T, "run_steps"), (T, "grates"), (M, "compute_all"), (M, "local_stiffness"),
                      (M, "type_summary"), (M, "type_medians")):
        f = getattr(mod, name)
        saved.append((mod, name, f))

        def timed(*x, _f=f, **k):
            c = time.perf_counter()
            r = _f(*x, **k)
            acc[0] += time.perf_counter() - c
            return r
        setattr(mod, name, timed)
    try:
        c = time.perf_counter()
        for _ in range(steps):
            env.step(a)
        tot = time.perf_counter() - c
    finally:
        for mod, name, f in saved:
            setattr(mod, name, f)
    return tot / steps, (tot - acc[0]) / steps


def free_threads(env_id, steps):
    """Two envs stepped by two threads with no barrier between steps: the
    ceiling for a vector env on this machine."""
    import threading

    from tissue_env.envs.therapy_env import make_registered

    envs = [make_registered(env_id, **NEUTRAL) for _ in range(2)]
    a = np.array([0.5, 0.0], np.float32)
    for e in envs:
        e.reset(seed=0)
        for _ in range(10):
            e.step(a)
    c = time.perf_counter()
    for _ in range(steps):
        envs[0].step(a)
    single = steps / (time.perf_counter() - c)
    th = [threading.Thread(target=lambda e=e: [e.step(a) for _ in range(steps)]) for e in envs]
    c = time.perf_counter()
    for t in th:
        t.start()
    for t in th:
        t.join()
    return 2 * steps / (time.perf_counter() - c) / single


def reset_time(env_id, k=10):
    env = gym.make(env_id)
    ts = []
    for i in range(k):
        c = time.perf_counter()
        env.reset(seed=i)
        ts.append(time.perf_counter() - c)
    env.close()
    return float(np.median(ts))


def med(xs):
    return f"{np.median(xs):.0f} ({min(xs):.0f}-{max(xs):.0f})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ids", nargs="*", default=["tissue_env/Therapy-v0", "tissue_env/TherapyLiquid-v0",
                                                "tissue_env/TherapyImage-v0"])
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    load = os.getloadavg()
    modes = [("single", 1), ("sync", 2), ("async", 2), ("vector_entry_point", 2), ("vector_entry_point", 4),
             ("vector_entry_point", 8)]
    rows = []
    for env_id in args.ids:
        name = lambda m, n: f"native{n}" if m == "vector_entry_point" and n > 2 else m  # noqa: E731
        blocks = {name(m, n): Block(env_id, m, n, **NEUTRAL) for m, n in modes}
        rates = {name(m, n): [] for m, n in modes}
        for _ in range(args.repeats):  # interleaved, so drift of the shared machine hits every mode alike
            for m, n in modes:
                rates[name(m, n)].append(blocks[name(m, n)].run(args.steps))
        for b in blocks.values():
            b.close()
        ratio = {m: float(np.median(np.array(rates[m]) / np.array(rates["single"]))) for m in rates}
        rnd = {m: Block(env_id, m, n) for m, n in (("single", 1), ("vector_entry_point", 2))}
        rnd_rates = {m: float(np.median([b.run(args.steps, random=True) for _ in range(3)])) for m, b in rnd.items()}
        for b in rnd.values():
            b.close()
        rt = reset_time(env_id)
        rows.append((env_id, rates, ratio, rnd_rates, rt))
        print(env_id, {m: med(v) for m, v in rates.items()}, ratio, rnd_rates, f"reset {rt * 1e3:.1f} ms", flush=True)
    lines = ["# Therapy environment speed", "",
             f"Command: `python scripts/bench_env.py {' '.join(sys.argv[1:])}`; {cpu_name()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}; load average before start {load[0]:.2f}; nothing else ran. "
             f"One env step = 1 time unit = 100 mechanics steps with growth. Throughput: constant neutral dose "
             f"(no episode ends), {args.steps} env steps per block, the four modes interleaved, median (min-max) of "
             f"{args.repeats} blocks; speed-up = median of the per-round ratios to the single env. 'native' is "
             f"make_vec's default here (the ids' vector_entry_point: one process, a thread per env, the "
             f"simulator's step loop runs without the GIL); sync/async are Gymnasium's vectorizers.", "",
             "| id | single env steps/s | make_vec sync, 2 envs | make_vec async, 2 workers | make_vec native, 2 envs "
             "on 2 threads | native, 4 / 8 envs on 2 threads | speed-up sync / async / native 2 / 4 / 8 | random "
             "actions incl. resets: single / native 2 | reset |",
             "|---|---|---|---|---|---|---|---|---|"]
    for env_id, rates, ratio, rnd_rates, rt in rows:
        lines.append(f"| {env_id} | {med(rates['single'])} | {med(rates['sync'])} | {med(rates['async'])} | "
                     f"{med(rates['vector_entry_point'])} | {med(rates['native4'])} / {med(rates['native8'])} | "
                     f"{ratio['sync']:.2f} / {ratio['async']:.2f} / {ratio['vector_entry_point']:.2f} / "
                     f"{ratio['native4']:.2f} / {ratio['native8']:.2f} | "
                     f"{rnd_rates['single']:.0f} / "
                     f"{rnd_rates['vector_entry_point']:.0f} | {rt * 1e3:.1f} ms |")
    step_s, py_s = zip(*[python_share("tissue_env/Therapy-v0", args.steps) for _ in range(3)])
    free = [free_threads("tissue_env/Therapy-v0", args.steps) for _ in range(args.repeats)]
    lines += ["", f"Where the 2-env speed-up goes (default scene): an env step takes {np.median(step_s) * 1e6:.0f} us, "
              f"of which {np.median(py_s) * 1e6:.0f} us ({np.median(py_s) / np.median(step_s) * 100:.0f} %) is outside "
              f"the compiled kernels, i.e. Python holding the GIL (median of 3 x {args.steps} steps, kernels timed by "
              f"wrapping them); two threads stepping two envs with no barrier between steps reach "
              f"{np.median(free):.2f}x ({min(free):.2f}-{max(free):.2f}, {args.repeats} rounds) a single env, the "
              f"ceiling for a vector env here."]
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    (out / "bench_env.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
