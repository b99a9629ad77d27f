"""Is a fidelity level good enough to train on?  For every task, the
reference policy and the best constant dose (from results/discrimination.json)
at the reference fidelity and at each cheaper level (``FIDELITY`` in
tissue_env/envs/config.py), on the same test seeds (the same patients):
mean return, outcome frequencies and time to outcome, and the difference of
each level's mean return from the reference's with its 95 % interval
(Welch: the trajectories differ, so the seeds pair only the patients).
A level agrees when every difference interval includes 0.  Also the cost:
env steps per second and reset time of each level (single env, this
machine; the benchmark proper is python -m studies.speed.bench_env).  Writes
results/fidelity.md and results/fidelity.json.

    python -m studies.tasks.fidelity [--test 100] [--tasks resistance,toxicity,hidden]
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from agents import ConstantDose, reference_policy
from studies import report
from tissue_env import cli
from tissue_env.envs import env_id
from tissue_env.envs.config import FIDELITY
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import TEST_SEEDS, evaluate, outcomes, returns, t_interval


def welch(a, b, level=0.95):
    """Mean of a - b and its interval (independent samples)."""
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = math.sqrt(va + vb)
    if se == 0:
        return float(a.mean() - b.mean()), float(a.mean() - b.mean()), float(a.mean() - b.mean())
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    h = float(stats.t.ppf(0.5 + level / 2, df) * se)
    m = float(a.mean() - b.mean())
    return m, m - h, m + h


def cost(task, level, steps=100):
    env = make_registered(task, fidelity=level)
    env.reset(seed=0)
    k = len(env.config.therapies)
    a = np.full(k, 0.5, np.float32) if env.config.action != "discrete" else 0
    spent, done, s = 0.0, -5, 0
    while done < steps:                  # step time only; an episode that ends is reset outside the clock
        c = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        if done >= 0:
            spent += time.perf_counter() - c
        done += 1
        if term or trunc:
            s += 1
            env.reset(seed=s)
    rate = steps / spent
    c = time.perf_counter()
    for s in range(20):
        env.reset(seed=s)
    return rate, (time.perf_counter() - c) / 20


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True)
    ap.add_argument("--tasks", default="resistance,toxicity,hidden")
    ap.add_argument("--test", type=int, default=100)
    return cli.parse(ap, "-m studies.tasks.fidelity", argv)


def run_study(args):
    out = Path(args.out)
    disc = json.loads((out / "discrimination.json").read_text())
    seeds = list(TEST_SEEDS[: args.test])
    rows, dump, costs = [], {}, {}
    for name in report.progress(args.tasks.split(","), "tasks", unit="task"):
        task = env_id(name)
        best = disc[name]["row"]["best_constant"]
        pols = {"reference": (lambda cfg, task=task: reference_policy(task, cfg), "reference"),
                f"constant {tuple(round(x, 2) for x in best)}": (lambda cfg, d=best: ConstantDose(cfg, list(d)),
                                                                 "constant")}
        for pname, (fac, key) in pols.items():
            recs = {}
            for lv in FIDELITY:
                known = disc[name].get(key) or []
                if lv == "reference" and [r["seed"] for r in known] == seeds:
                    recs[lv] = known      # the discrimination study ran exactly these episodes already
                else:
                    recs[lv] = evaluate(fac, task, seeds, overrides={"fidelity": lv}, workers=args.workers)
            dump[f"{name}/{pname}"] = recs
            ref = recs["reference"]
            for lv, rec in recs.items():
                if (task, lv) not in costs:      # one speed measurement per task and level, not per policy
                    costs[task, lv] = cost(task, lv)
                rate, reset = costs[task, lv]
                m, lo, hi = welch(returns(rec), returns(ref))
                t_end = np.mean([r["steps"] for r in rec])
                rows.append([task, pname, lv, str(t_interval(returns(rec))), outcomes(rec), f"{t_end:.1f}",
                             "-" if lv == "reference" else f"{m:.2f} [{lo:.2f}, {hi:.2f}]"
                             + ("" if lo <= 0 <= hi else " **differs**"), f"{rate:.0f}", f"{1e3 * reset:.1f}"])
                report.say(" | ".join(str(x) for x in rows[-1]))
    lines = report.header("Fidelity levels against the reference, per task", args.command,
                          f"Test seeds: the first {args.test} of TEST_SEEDS (the same patients at every level). "
                          f"Levels: {json.dumps(FIDELITY)}.  Difference = level - reference mean return (Welch "
                          f"95 % interval).  Speed: one env, this machine, raise doses at 0.5, 100 steps after 5; "
                          f"reset: mean of 20.")
    lines += report.table(["task", "policy", "fidelity", "return", "outcomes", "mean steps",
                           "difference from reference", "env steps/s", "reset ms"], rows)
    report.write(out / "fidelity.md", lines, echo=True)
    (out / "fidelity.json").write_text(json.dumps(dump))


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
