"""Speed of the therapy environment: env steps per second and reset time.
Not a test.

    python -m studies.speed.bench_env [--steps 200] [--repeats 21] [--ids tissue_env/Therapy-v0 ...]

For each id (default scene: about 100 cells, one control step = 1 time
unit = 100 mechanics steps, growth on): env steps per second of a single
env and of `gymnasium.make_vec` with 2 envs in "sync", "async", the
native mode (this process + worker processes, the default) and its threads
backend, and native with 4 and 8 envs on 2 workers (vector steps x envs =
env steps), interleaved round by round; the same with random actions,
episode ends and resets included; `reset()` time; and where the 2-env
vector env loses against 2x (GIL share, free-running ceilings, barrier).  Nothing else should
run on the machine meanwhile; the script cannot know whether anything did, so the output gives what was
measured of the load: the 1-minute load average before the start and at the end, and the share of the
cores busy over the run (studies.speed.throughput.load_note).  Writes results/bench_env.md.
"""
import os
import time

import gymnasium as gym
import numpy as np

import tissue_env  # noqa: F401
from studies import report
from studies.speed.throughput import cpu_ticks, load_note
from tissue_env import cli

SCRIPT = "-m studies.speed.bench_env"

NEUTRAL = dict(horizon=10 ** 6, f_max=1.0)  # throughput blocks: no episode ends, no resets
DOSE = np.array([0.5, 0.0], np.float32)  # raise_a0 0.5: a0_m = 1.0, a neutral mutant


class Block:
    """One way of stepping the env, created once; .run(k) times k env steps."""

    def __init__(self, env_id, mode, n_envs, seed=0, **kw):
        self.mode, self.n = mode, n_envs
        if mode == "single":
            self.env = gym.make(env_id, **kw)
        elif mode == "threads":
            self.env = gym.make_vec(env_id, num_envs=n_envs, backend="threads", **kw)
        elif mode == "pipe":  # the native vector env with the channel non-x86 machines get
            self.env = gym.make_vec(env_id, num_envs=n_envs, channel="pipe", **kw)
        elif mode.startswith("sb3"):  # SB3's step() returns (obs, rewards, dones, infos) and resets by itself
            from stable_baselines3.common.env_util import make_vec_env
            from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

            from tissue_env.envs.sb3 import make_sb3_vec_env

            if mode == "sb3_native":
                self.env = make_sb3_vec_env(env_id, n_envs, seed=seed, env_kwargs=kw)
            else:
                cls = SubprocVecEnv if mode == "sb3_subproc" else DummyVecEnv
                self.env = make_vec_env(f"tissue_env:{env_id}", n_envs, seed=seed, env_kwargs=kw, vec_env_cls=cls)
        else:
            self.env = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode=mode, **kw)
        if mode.startswith("sb3"):
            self.env.reset()
        else:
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
            out = env.step(a)
            if self.mode == "single" and (out[2] or out[3]):
                env.reset()
        return (k // self.n) * self.n / (time.perf_counter() - c)

    def close(self):
        self.env.close()


def python_share(env_id, steps):
    """Time per env step and the part of it outside the compiled step loop
    (which releases the GIL; the rest, the guard's and observation's own
    short compiled calls included, holds it): ``Tissue.kernel_seconds``."""
    env = gym.make(env_id, **NEUTRAL).unwrapped
    env.reset(seed=0)
    a = np.array([0.5, 0.0], np.float32)
    for _ in range(20):
        env.step(a)
    k0 = env.core.tissue.kernel_seconds
    c = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    tot = time.perf_counter() - c
    return tot / steps, (tot - (env.core.tissue.kernel_seconds - k0)) / steps


def _two_envs(env_id):
    from tissue_env.envs.therapy_env import make_registered

    envs = [make_registered(env_id, **NEUTRAL) for _ in range(2)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
        for _ in range(10):
            e.step(DOSE)
    return envs


def _single_rate(env, steps):
    c = time.perf_counter()
    for _ in range(steps):
        env.step(DOSE)
    return steps / (time.perf_counter() - c)


def barrier_ceiling(env_id, steps):
    """Two envs stepped in turn by one thread, each step timed: a vector env
    that waits for the slower of the two every step can at best reach
    sum(t0 + t1) / sum(max(t0, t1)) a single env, even with free cores."""
    envs = _two_envs(env_id)
    t = np.zeros((steps, 2))
    for k in range(steps):
        for i, e in enumerate(envs):
            c = time.perf_counter()
            e.step(DOSE)
            t[k, i] = time.perf_counter() - c
    return float(t.sum() / t.max(1).sum()), float(np.mean(t.std(0) / t.mean(0)))


def free_threads(env_id, steps):
    """Two envs stepped by two threads with no barrier between steps: the
    threads' ceiling (their Python parts share one GIL)."""
    import threading

    envs = _two_envs(env_id)
    single = _single_rate(envs[0], steps)
    th = [threading.Thread(target=lambda e=e: [e.step(DOSE) for _ in range(steps)]) for e in envs]
    c = time.perf_counter()
    for t in th:
        t.start()
    for t in th:
        t.join()
    return 2 * steps / (time.perf_counter() - c) / single


def _free_worker(env_id, steps, go, out):
    from tissue_env.envs.therapy_env import make_registered

    env = make_registered(env_id, **NEUTRAL)
    env.reset(seed=1)
    for _ in range(10):
        env.step(DOSE)
    out.put("ready")
    go.wait()
    c = time.perf_counter()
    for _ in range(steps):
        env.step(DOSE)
    out.put(time.perf_counter() - c)


def free_processes(env_id, steps):
    """This process and a forked one each step an env with no barrier: the
    machine's ceiling for two envs on two cores (no GIL, no waiting)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    env = _two_envs(env_id)[0]
    single = _single_rate(env, steps)
    go, out = ctx.Event(), ctx.Queue()
    p = ctx.Process(target=_free_worker, args=(env_id, steps, go, out))
    p.start()
    out.get()
    go.set()
    mine = 1.0 / _single_rate(env, steps) * steps
    other = out.get()
    p.join()
    return 2 * steps / max(mine, other) / single


def channel_round_trips(k=2000):
    """Median round trip (us) of a no-work command between this process and a
    worker: shared memory and pipe, both ends polling (spin 5 ms), and the pipe
    with both ends sleeping at once (spin 0: each message wakes a sleeper)."""
    from tissue_env.envs import vector_env

    out = {}
    for name, channel, spin in (("shared memory, polling", "shm", vector_env.SPIN),
                                ("pipe, polling", "pipe", vector_env.SPIN), ("pipe, sleeping", "pipe", 0.0)):
        venv = vector_env.TherapyVectorEnv(2, workers=2, spin=spin, channel=channel, **NEUTRAL)
        ts = []
        for _ in range(k):
            c = time.perf_counter()
            venv.ping()
            ts.append(time.perf_counter() - c)
        venv.close()
        out[name] = float(np.median(ts)) * 1e6
    return out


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


MODES = [  # (name, vectorization mode, envs, what it is)
    ("single", "single", 1, "`gym.make`, one env"),
    ("sync", "sync", 2, "Gymnasium SyncVectorEnv, 2 envs"),
    ("async", "async", 2, "Gymnasium AsyncVectorEnv, 2 envs in 2 worker processes"),
    ("native2", "vector_entry_point", 2, "native (default `make_vec`), 2 envs on 2 workers: this process + 1 worker "
                                         "process"),
    ("threads2", "threads", 2, "native, `backend=\"threads\"`, 2 envs on 2 threads"),
    ("pipe2", "pipe", 2, "native, 2 envs on 2 workers, pipe channel (what non-x86 machines use)"),
    ("native4", "vector_entry_point", 4, "native, 4 envs on 2 workers"),
    ("native8", "vector_entry_point", 8, "native, 8 envs on 2 workers"),
    ("sb3_dummy", "sb3_dummy", 2, "SB3 DummyVecEnv, 2 envs"),
    ("sb3_subproc", "sb3_subproc", 2, "SB3 SubprocVecEnv, 2 envs"),
    ("sb3_native", "sb3_native", 2, "SB3 `tissue_env.envs.sb3.NativeVecEnv`, 2 envs on 2 workers"),
]


def main(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--ids", nargs="*", default=["tissue_env/Therapy-v0", "tissue_env/TherapyLiquid-v0",
                                                "tissue_env/TherapyImage-v0"])
    args = cli.parse(ap, SCRIPT, argv)
    load, ticks = os.getloadavg(), cpu_ticks()
    rows = []
    for env_id in args.ids:
        blocks = {name: Block(env_id, mode, n, **NEUTRAL) for name, mode, n, _ in MODES}
        rates = {name: [] for name in blocks}
        # interleaved, so drift of the shared machine hits every mode alike, in alternating order
        for r in report.progress(range(args.repeats), env_id, unit="round"):
            for name in (list(blocks) if r % 2 == 0 else list(blocks)[::-1]):
                rates[name].append(blocks[name].run(args.steps))
        for b in blocks.values():
            b.close()
        ratio = {m: np.array(rates[m]) / np.array(rates["single"]) for m in rates}
        rnd = {m: Block(env_id, m, n) for m, n in (("single", 1), ("vector_entry_point", 2))}
        rnd_rates = {m: float(np.median([b.run(args.steps, random=True) for _ in range(3)])) for m, b in rnd.items()}
        for b in rnd.values():
            b.close()
        rt = reset_time(env_id)
        rows.append((env_id, rates, ratio, rnd_rates, rt))
        print(env_id, {m: med(v) for m, v in rates.items()}, {m: f"{np.median(r):.2f}" for m, r in ratio.items()},
              rnd_rates, f"reset {rt * 1e3:.1f} ms", flush=True)
    lines = report.header(
        "Therapy environment speed", args.command,
        f"{load_note(load[0], os.getloadavg()[0], ticks, cpu_ticks())} One env step = 1 time unit = 100 mechanics "
        f"steps with growth. Throughput: constant neutral dose (no episode ends), {args.steps} env steps per block, "
        f"all modes interleaved round by round (order reversed every other round), median (min-max) of "
        f"{args.repeats} blocks; speed-up = median (min-max) of the per-round ratios to the single env. A vector "
        f"env's rate counts env steps (vector steps x envs).")
    lines += ["| id | mode | env steps/s | speed-up |", "|---|---|---|---|"]
    for env_id, rates, ratio, _, _ in rows:
        for name, _, _, what in MODES:
            r = ratio[name]
            lines.append(f"| {env_id} | {what} | {med(rates[name])} | {np.median(r):.2f} "
                         f"({r.min():.2f}-{r.max():.2f}) |")
    lines += ["", "Random actions, episode ends and resets included (median of 3 blocks), and `reset()`:", "",
              "| id | single env steps/s | native, 2 envs | reset |", "|---|---|---|---|"]
    for env_id, _, _, rnd_rates, rt in rows:
        lines.append(f"| {env_id} | {rnd_rates['single']:.0f} | {rnd_rates['vector_entry_point']:.0f} | "
                     f"{rt * 1e3:.1f} ms |")
    dflt = "tissue_env/Therapy-v0"
    step_s, py_s = zip(*[python_share(dflt, args.steps) for _ in range(3)])
    bar, cv = zip(*[barrier_ceiling(dflt, args.steps) for _ in range(3)])
    free_p = [free_processes(dflt, args.steps) for _ in range(args.repeats)]
    free_t = [free_threads(dflt, args.steps) for _ in range(args.repeats)]
    rtt = channel_round_trips()
    lines += ["", f"Where a 2-env vector env's time goes ({dflt}): an env step takes {np.median(step_s) * 1e6:.0f} us, "
              f"of which {np.median(py_s) * 1e6:.0f} us ({np.median(py_s) / np.median(step_s) * 100:.0f} %) is outside "
              f"the compiled step loop, i.e. Python holding the GIL (median of 3 x {args.steps} steps, "
              f"`Tissue.kernel_seconds`).  Two envs stepping freely, no barrier between steps: in two processes "
              f"{np.median(free_p):.2f}x ({min(free_p):.2f}-{max(free_p):.2f}, {args.repeats} rounds) a single env, "
              f"in two threads {np.median(free_t):.2f}x ({min(free_t):.2f}-{max(free_t):.2f}): the machine's "
              f"ceiling (two cores running at once run slower than one alone).  A vector env also waits for the "
              f"slower env each step: env step times vary by {np.median(cv) * 100:.0f} % (coefficient of variation), "
              f"which alone caps 2 envs at {np.median(bar):.2f}x on ideal cores (per-step times of two envs stepped "
              f"in turn, 3 x {args.steps} steps).  Each step also pays a command/reply round trip to the worker: "
              + ", ".join(f"{k} {v:.0f} us" for k, v in rtt.items())
              + " (median of 2000 no-work round trips)."]
    report.write(os.path.join(args.out, "bench_env.md"), lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
