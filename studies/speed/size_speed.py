"""Speed at lesion size (issue 34, item 4): env steps per second of one therapy env on one core at
n0 = 100, 400 and 1,600 cells and each fidelity level, beside the bare simulator's cell-steps per second
on the same tissue.

    python -m studies.speed.size_speed [--task toxicity] [--sizes 100,400,1600] [--rounds 5] [--steps 40]
        [--vector 2]

Env: the task's size id (``tissue_env.envs.size_id``) with the episode kept running (horizon, bounds,
progression and the toxicity limit lifted: ``studies.speed.throughput._open``), a constant dose of 0.5,
``--steps`` env steps per block after a warm-up block (a patient cured or lost is followed by the next one;
the resets are not timed).  Env cell-steps/s = cells x mechanics steps per
control step (substeps included: ``Tissue.time_steps``) / wall time.  Bare simulator: a copy of the env's
tissue after the warm-up, stepped by ``Tissue.step`` with the same ``dt``, number of steps and growth, with
no observation, reward or dose: the same work the env asks of the simulator.  Env and bare interleaved
round by round (order reversed every other round); rates are medians (min-max) over rounds, the ratio the
median of the per-round ratios.  One process, one numba thread.  Nothing else should run meanwhile; the
report states the machine's load as measured (``studies.speed.throughput.load_note``).

With ``--vector K`` a second table: the ids' native vector env (``gym.make_vec(id, num_envs=K)``, env i on
lane i % workers, as many workers as envs up to the usable cores) against one env in this process, both
built with the same overrides and stepped at the same dose, interleaved round by round, at each size and
fidelity; env steps/s count vector steps x envs.  That table runs after the first, with every core the
vector env's.
"""
from __future__ import annotations

import os
import time

import numpy as np

from studies import report
from studies.speed.throughput import _open, cpu_ticks, load_note, med
from tissue_env import cli

SCRIPT = "-m studies.speed.size_speed"


def _env(task, n0, fidelity):
    from tissue_env.envs import size_id
    from tissue_env.envs.therapy_env import make_registered

    sid = size_id(task, n0)
    env = make_registered(sid, fidelity=fidelity, **_open(sid))
    env.reset(seed=0)
    return env


def env_block(env, steps):
    """``steps`` env steps at a constant 0.5 dose.

    :param env: the env.
    :param steps: env steps.
    :returns: ``(seconds, cell-steps done)``.
    """
    a = np.full(env.action_space.shape, 0.5, env.action_space.dtype)
    cells, sec = 0.0, 0.0
    for _ in range(steps):
        tis = env.core.tissue
        s0, n = tis.time_steps, tis.n
        t0 = time.perf_counter()
        *_, term, trunc, _ = env.step(a)
        sec += time.perf_counter() - t0
        cells += n * (env.core.tissue.time_steps - s0)
        if term or trunc:   # a cured or lost patient: the next one (the reset is not timed)
            env.reset()
    return sec, cells


def run(task, sizes, fidelities, rounds, steps):
    """The measurements, env and bare simulator interleaved round by round.

    :param task: a therapy task's name.
    :param sizes: the n0 values.
    :param fidelities: the fidelity levels.
    :param rounds: rounds per (size, level).
    :param steps: env steps per block.
    :returns: ``{(n0, fidelity): {"env", "bare", "ratio", "ms", "cells"}}`` (rates in cell-steps/s).
    """
    import numba

    numba.set_num_threads(1)
    out = {}
    for n0 in sizes:
        for fid in fidelities:
            env = _env(task, n0, fid)
            env_block(env, 5)   # warm-up: compiled, relaxed
            cfg = env.config
            rec = {"env": [], "bare": [], "ratio": [], "ms": []}
            for r in range(rounds):
                order = ("env", "bare") if r % 2 == 0 else ("bare", "env")
                got = {}
                for what in order:
                    if what == "env":
                        sec, cells = env_block(env, steps)
                        got["env"] = cells / sec
                        rec["ms"].append(1e3 * sec / steps)
                    else:
                        t = env.core.tissue.copy()
                        s0, n = t.time_steps, t.n
                        t0 = time.perf_counter()
                        for _ in range(steps):
                            t.step(cfg.steps_per_control, cfg.dt, substep=True)
                        sec = time.perf_counter() - t0
                        got["bare"] = n * (t.time_steps - s0) / sec
                rec["env"].append(got["env"])
                rec["bare"].append(got["bare"])
                rec["ratio"].append(got["env"] / got["bare"])
            rec["cells"] = env.core.tissue.n
            out[(n0, fid)] = rec
            env.close()
    return out


def vector_block(env, steps):
    """``steps`` vector steps at a constant 0.5 dose (the vector env resets its own lanes).

    :param env: the vector env.
    :param steps: vector steps.
    :returns: env steps per second (vector steps x envs / wall time).
    """
    a = np.full(env.action_space.shape, 0.5, env.action_space.dtype)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return steps * env.num_envs / (time.perf_counter() - t0)


def run_vector(task, sizes, fidelities, rounds, steps, n_envs):
    """The native vector env against one env, interleaved round by round.

    :param task: a therapy task's name.
    :param sizes: the n0 values.
    :param fidelities: the fidelity levels.
    :param rounds: rounds per (size, level).
    :param steps: vector steps per block (the single env does ``steps x n_envs`` env steps).
    :param n_envs: envs in the vector env.
    :returns: ``{(n0, fidelity): {"single", "vector", "ratio"}}`` (env steps/s; ratio per round).
    """
    import gymnasium as gym

    from tissue_env.envs import size_id

    out = {}
    for n0 in sizes:
        for fid in fidelities:
            sid = size_id(task, n0)
            one = _env(task, n0, fid)
            vec = gym.make_vec(sid, num_envs=n_envs, fidelity=fid, **_open(sid))
            vec.reset(seed=0)
            env_block(one, 5)
            vector_block(vec, 5)
            rec = {"single": [], "vector": [], "ratio": []}
            for r in range(rounds):
                got = {}
                for what in (("single", "vector") if r % 2 == 0 else ("vector", "single")):
                    if what == "single":
                        sec, _ = env_block(one, steps * n_envs)
                        got["single"] = steps * n_envs / sec
                    else:
                        got["vector"] = vector_block(vec, steps)
                rec["single"].append(got["single"])
                rec["vector"].append(got["vector"])
                rec["ratio"].append(got["vector"] / got["single"])
            out[(n0, fid)] = rec
            one.close()
            vec.close()
    return out


def vector_lines(res, n_envs):
    """The vector table's lines.

    :param res: :func:`run_vector`'s result.
    :param n_envs: envs in the vector env.
    :returns: the lines.
    """
    rows = [[n0, fid, med(rec["single"]), med(rec["vector"]), med(rec["ratio"], "{:.2f}") + "x"]
            for (n0, fid), rec in res.items()]
    return (["", f"Native vector env, {n_envs} envs (`gym.make_vec`), against one env in this process, "
                 f"interleaved; medians (min-max) over rounds; speed-up = median of the per-round ratios.", ""]
            + report.table(["n0", "fidelity", "one env: env steps/s", f"vector env ({n_envs} envs): env steps/s",
                            "speed-up"], rows))


def main(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--task", default="toxicity")
    ap.add_argument("--sizes", default="100,400,1600")
    ap.add_argument("--fidelities", default="reference,fast,faster")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40, help="env steps per block")
    ap.add_argument("--vector", type=int, default=0, help="also the native vector env with this many envs (0: not)")
    args = cli.parse(ap, SCRIPT, argv)
    sizes = [int(x) for x in args.sizes.split(",")]
    fids = args.fidelities.split(",")
    load0, ticks0, c0 = os.getloadavg()[0], cpu_ticks(), time.perf_counter()
    res = run(args.task, sizes, fids, args.rounds, args.steps)
    note = load_note(load0, os.getloadavg()[0], ticks0, cpu_ticks())
    rows = []
    for (n0, fid), rec in res.items():
        base = res.get((sizes[0], fid))
        cost = np.median(rec["ms"]) / np.median(base["ms"]) if base else float("nan")
        rows.append([n0, fid, rec["cells"], med([1e3 / m for m in rec["ms"]]), med(rec["ms"], "{:.2f}"),
                     f"{cost:.2f}x ({n0 / sizes[0]:g}x the cells)", med([x / 1e6 for x in rec["env"]], "{:.2f}"),
                     med([x / 1e6 for x in rec["bare"]], "{:.2f}"), med([100 * x for x in rec["ratio"]], "{:.0f}")
                     + " %"])
    lines = report.header(
        f"Speed at lesion size: the {args.task} task at {', '.join(map(str, sizes))} cells", args.command,
        f"One env on one core (one numba thread), {args.rounds} rounds of {args.steps} env steps at a constant "
        f"dose of 0.5, the episode kept running; env and bare simulator interleaved. {note} Wall time "
        f"{time.perf_counter() - c0:.0f} s.")
    lines += report.table(["n0", "fidelity", "cells at the end", "env steps/s", "ms / env step",
                           "cost vs the smallest size", "env M cell-steps/s", "bare simulator M cell-steps/s",
                           "env / bare"], rows)
    if args.vector:
        vres = run_vector(args.task, sizes, fids, args.rounds, max(1, args.steps // args.vector), args.vector)
        lines += vector_lines(vres, args.vector)
        note = load_note(load0, os.getloadavg()[0], ticks0, cpu_ticks())
        lines += ["", f"Both tables: {note} Wall time {time.perf_counter() - c0:.0f} s."]
        res = {"single": res, "vector": vres}
    report.write(os.path.join(args.out, "size_speed.md"), lines, echo=True)
    return res


if __name__ == "__main__":
    main()
