"""Training throughput of the therapy envs at each fidelity level: env steps
per second of one env and of the native vector env with 8 envs (and SB3's
``NativeVecEnv``), the lanes' speed-up, the cost of ``reset()`` against one
env step, and the share of an env step spent outside the compiled step loop.

    python -m studies.speed.throughput [--ids tissue_env/Therapy-v0 ...] [--rounds 11] [--steps 200]

Throughput blocks: a constant neutral dose (0.5 of the first therapy), no
episode end (horizon and bounds lifted), ``--steps`` env steps per block;
the same ``--envs`` episodes (seeds 0..envs-1) stepped in turn by one
process ("one core") and by the vector envs, so that the speed-up compares
the same work; every mode of an id interleaved round by round (order reversed every other
round) so that drift of a shared machine hits all alike; rates are medians
(min-max) over rounds, speed-ups medians of the per-round ratios to the
single env.  Reset: ``reset(seed=s)`` for 300 distinct seeds after 200
others (the template level's pool of 128 relaxed tissues is built in the
first ones), median, against the median env step of the same env.  Outside
the step loop: ``1 - (time in run_steps) / (env step time)`` from
``Tissue.kernel_seconds`` (the guard's and the observation's own compiled
calls count as outside).  The ODE env of the comparison is measured side by
side, in the same interleaved rounds: :class:`OdeChemoEnv`, a Gymnasium env
on the four-state chemotherapy ODE of de Pillis & Radunskaya (2003) that
DTRGym's AhnChemo env integrates (normal, tumour and immune cells and the
drug; one env step = one day by ``scipy.integrate.odeint``; DTRGym itself is
not on the package registry), one env on one core.  Nothing else should run
meanwhile; the report gives what was measured of the machine's load: the
1-minute load average before the start and at the end, and the share of the
cores busy over the run (``/proc/stat``; this run's own processes included).
"""
from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from studies import report
from tissue_env import cli

SCRIPT = "-m studies.speed.throughput"
OPEN = dict(horizon=10 ** 6, f_max=1.0, n_bounds=(0.1, 20.0))


def _open(env_id):
    """Overrides that keep an episode running through a throughput block."""
    from tissue_env.envs.therapy_env import make_registered

    cfg = make_registered(env_id).config
    kw = dict(OPEN)
    if cfg.progression is not None:
        kw["progression"] = None
    if cfg.toxicity is not None:   # the toxicity state is still computed every step, its limit never reached
        kw["toxicity"] = dataclasses.replace(cfg.toxicity, limit=1e6)
    return kw


class OdeChemoEnv:
    """A therapy env on an ODE, for scale: de Pillis & Radunskaya's (2003)
    chemotherapy model as DTRGym's AhnChemo env uses it, normal cells N,
    tumour T, immune cells I and drug C::

        N' = r2 N (1 - b2 N) - c4 T N - a3 (1 - e^-C) N
        T' = r1 T (1 - b1 T) - c2 I T - c3 T N - a2 (1 - e^-C) T
        I' = s + rho I T / (alpha + T) - c1 I T - d1 I - a1 (1 - e^-C) I
        C' = -d2 C + u

    One step integrates one day at dose ``u = action[0]`` (in [0, 1]) with
    ``scipy.integrate.odeint``; observation (N, T, I, C), reward -T - 0.1 u;
    the episode never ends (as the throughput blocks' therapy envs).
    """

    P = dict(a1=0.2, a2=0.3, a3=0.1, b1=1.0, b2=1.0, c1=1.0, c2=0.5, c3=1.0, c4=1.0, d1=0.2, d2=1.0, r1=1.5,
             r2=1.0, s=0.33, alpha=0.3, rho=0.01)
    X0 = (1.0, 0.7, 0.15, 0.0)

    def __init__(self):
        import gymnasium as gym

        self.action_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Box(0.0, np.inf, (4,), np.float32)
        self.x = np.array(self.X0)

    @classmethod
    def rhs(cls, x, t, u):
        p = cls.P
        n, tu, im, c = x
        kill = 1.0 - np.exp(-c)
        return (p["r2"] * n * (1 - p["b2"] * n) - p["c4"] * tu * n - p["a3"] * kill * n,
                p["r1"] * tu * (1 - p["b1"] * tu) - p["c2"] * im * tu - p["c3"] * tu * n - p["a2"] * kill * tu,
                p["s"] + p["rho"] * im * tu / (p["alpha"] + tu) - p["c1"] * im * tu - p["d1"] * im
                - p["a1"] * kill * im,
                -p["d2"] * c + u)

    def reset(self, seed=None):
        self.x = np.array(self.X0)
        return self.x.astype(np.float32), {}

    def step(self, action):
        from scipy.integrate import odeint

        u = float(np.clip(action[0], 0.0, 1.0))
        self.x = odeint(self.rhs, self.x, (0.0, 1.0), args=(u,))[-1]
        return self.x.astype(np.float32), float(-self.x[1] - 0.1 * u), False, False, {}

    def close(self):
        pass


class Block:
    def __init__(self, env_id, fidelity, mode, n):
        from tissue_env.envs.sb3 import make_sb3_vec_env
        from tissue_env.envs.therapy_env import make_registered
        from tissue_env.envs.vector_env import TherapyVectorEnv

        kw = dict(_open(env_id), fidelity=fidelity)
        self.mode, self.n = mode, n
        if mode == "ode":   # the ODE env of the comparison: n episodes in turn, as "single"
            self.envs = [OdeChemoEnv() for _ in range(n)]
            for e in self.envs:
                e.reset()
            self.env = self.envs[0]
            k = 1
        elif mode == "single":   # the same n episodes as the vector envs', stepped in turn by this process
            self.envs = [make_registered(env_id, **kw) for _ in range(n)]
            for i, e in enumerate(self.envs):
                e.reset(seed=i)
            self.env = self.envs[0]
            k = self.env.action_space.shape[0]
        elif mode == "native":
            self.env = TherapyVectorEnv(n, preset=env_id, **kw)
            self.env.reset(seed=0)
            k = self.env.single_action_space.shape[0]
        else:
            self.env = make_sb3_vec_env(env_id, n, seed=0, env_kwargs=kw)
            self.env.reset()
            k = self.env.action_space.shape[0]
        d = np.zeros(k, np.float32)
        d[0] = 0.5
        self.a = d if mode in ("single", "ode") else np.tile(d, (n, 1))
        self.run(10)

    def run(self, k):
        c = time.perf_counter()
        for _ in range(max(1, k // self.n)):
            if self.mode in ("single", "ode"):
                for e in self.envs:
                    out = e.step(self.a)
                    if out[2] or out[3]:   # an episode that ends anyway (extinction): the vector envs reset too
                        e.reset()
            else:
                self.env.step(self.a)
        return max(1, k // self.n) * self.n / (time.perf_counter() - c)

    def close(self):
        for e in getattr(self, "envs", [self.env]):
            e.close()


def outside_share(env_id, fidelity, steps):
    """(env step seconds, share outside run_steps) of one env, over ``steps``
    timed steps (an episode that ends anyway is reset, untimed)."""
    from tissue_env.envs.therapy_env import make_registered

    env = make_registered(env_id, fidelity=fidelity, **_open(env_id))
    env.reset(seed=1)
    a = np.zeros(env.action_space.shape[0], np.float32)
    a[0] = 0.5
    tot = kern = 0.0
    for i in range(steps + 10):
        k0 = env.core.tissue.kernel_seconds
        c = time.perf_counter()
        out = env.step(a)
        if i >= 10:
            tot += time.perf_counter() - c
            kern += env.core.tissue.kernel_seconds - k0
        if out[2] or out[3]:
            env.reset(seed=2 + i)
    return tot / steps, 1.0 - kern / tot


def reset_cost(env_id, fidelity, k=300, warm=200):
    """(median reset seconds over k fresh seeds, after ``warm`` others; median step seconds)."""
    from tissue_env.envs.therapy_env import make_registered

    env = make_registered(env_id, fidelity=fidelity)
    for s in range(warm):
        env.reset(seed=10_000 + s)
    ts, st = [], []
    a = np.zeros(env.action_space.shape[0], np.float32)
    a[0] = 0.5
    for s in range(k):
        c = time.perf_counter()
        env.reset(seed=20_000 + s)
        ts.append(time.perf_counter() - c)
        c = time.perf_counter()
        env.step(a)
        st.append(time.perf_counter() - c)
    return float(np.median(ts)), float(np.median(st))


def cpu_ticks():
    """(busy, total) clock ticks of all cores since boot from ``/proc/stat``,
    or None where there is none (not Linux)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)   # idle + iowait
    return sum(v) - idle, sum(v)


def load_note(load0, load1, t0, t1):
    """The measured load of the run, in words."""
    busy = "not measured (no /proc/stat)"
    if t0 is not None and t1 is not None and t1[1] > t0[1]:
        busy = f"{(t1[0] - t0[0]) / (t1[1] - t0[1]) * 100:.0f} %"
    return (f"Load average (1 min) before the start {load0:.2f}, at the end {load1:.2f}; cores busy over the run "
            f"{busy} of {os.cpu_count()} (this run's own processes included).")


def med(xs, f="{:.0f}"):
    return f"{f.format(np.median(xs))} ({f.format(min(xs))}-{f.format(max(xs))})"


def main(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--ids", nargs="*", default=["tissue_env/Therapy-v0", "tissue_env/TherapyResistance-v0",
                                                "tissue_env/TherapyToxicity-v0", "tissue_env/TherapyCollateral-v0",
                                                "tissue_env/TherapyHidden-v0"])
    from tissue_env.envs.config import FIDELITY

    ap.add_argument("--fidelities", default=",".join(FIDELITY), help="comma-separated levels (default: all)")
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--envs", type=int, default=8)
    args = cli.parse(ap, SCRIPT, argv)
    load = os.getloadavg()[0]
    ticks = cpu_ticks()
    fids = args.fidelities.split(",")
    modes = [("single", args.envs), ("native", args.envs), ("sb3", args.envs), ("ode", args.envs)]
    rows = []
    for env_id in report.progress(args.ids, "ids", unit="id"):
        for fid in fids:
            blocks = {m: Block(env_id, fid, m, n) for m, n in modes}
            rates = {m: [] for m in blocks}
            for r in range(args.rounds):
                for m in (list(blocks) if r % 2 == 0 else list(blocks)[::-1]):
                    rates[m].append(blocks[m].run(args.steps))
            for b in blocks.values():
                b.close()
            ratio = {m: np.array(rates[m]) / np.array(rates["single"]) for m in rates}
            step_s, outside = zip(*[outside_share(env_id, fid, args.steps) for _ in range(3)])
            rs, ss = reset_cost(env_id, fid)
            rows.append(dict(id=env_id, fidelity=fid, rates=rates, ratio=ratio, outside=float(np.median(outside)),
                             step_ms=float(np.median(step_s)) * 1e3, reset_ms=rs * 1e3, reset_steps=rs / ss))
            report.say(f"{env_id} {fid}: single {med(rates['single'])}, {args.envs} envs {med(rates['native'])} "
                       f"({np.median(ratio['native']):.2f}x), ODE env {med(rates['ode'])}, "
                       f"outside {np.median(outside) * 100:.0f} %, "
                       f"reset {rs * 1e3:.2f} ms = {rs / ss:.2f} steps")
    note = load_note(load, os.getloadavg()[0], ticks, cpu_ticks())
    lines = report.header(
        "Training throughput: env steps per second, lanes, reset and overhead, per fidelity", args.command,
        f"{note}  {args.steps} env steps per block, "
        f"{args.rounds} interleaved rounds; rates median (min-max) over rounds; speed-up: median (min-max) of the "
        f"per-round ratios to one env.  A vector env's rate counts env steps (vector steps x envs).  Reset: median "
        f"of 300 fresh seeds after 200 others, in env steps (median step of the same env).  Outside: share of an "
        f"env step outside the compiled step loop (median of 3 x {args.steps} steps).  ODE env: the four-state "
        f"chemotherapy ODE of de Pillis & Radunskaya (2003) that DTRGym's AhnChemo integrates (this script's "
        f"OdeChemoEnv, one day per step by scipy's odeint), {args.envs} episodes in turn on one core, in the same "
        f"rounds; 'one core vs ODE env': median of the per-round ratios of the one-core rate to the ODE env's.")
    lines += report.table(
        ["id", "fidelity", f"one core, {args.envs} envs in turn (steps/s)", f"native, {args.envs} envs", "speed-up",
         f"SB3 NativeVecEnv, {args.envs} envs", "speed-up", "ODE env, one core", "one core vs ODE env",
         "env step (ms)", "outside step loop",
         "reset (ms)", "reset (env steps)"],
        [[r["id"], r["fidelity"], med(r["rates"]["single"]), med(r["rates"]["native"]),
          med(r["ratio"]["native"], "{:.2f}"), med(r["rates"]["sb3"]), med(r["ratio"]["sb3"], "{:.2f}"),
          med(r["rates"]["ode"]), med(1.0 / r["ratio"]["ode"], "{:.2f}"), f"{r['step_ms']:.2f}",
          f"{r['outside'] * 100:.0f} %", f"{r['reset_ms']:.2f}", f"{r['reset_steps']:.2f}"] for r in rows])
    report.write(os.path.join(args.out, "throughput.md"), lines, echo=True)


if __name__ == "__main__":
    main()
