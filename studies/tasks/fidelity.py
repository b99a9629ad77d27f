"""Is a fidelity level good enough to train on?  For every task, the
reference policy and the best constant dose (from results/discrimination.json)
at the reference fidelity and at each cheaper level (``FIDELITY`` in
tissue_env/envs/config.py), on the same patients (validation seeds by
default: a fidelity level is a choice, and choices are made on validation
patients).  Per policy and level: mean return, outcome frequencies, time to
outcome, and the level's difference from the reference fidelity, **paired**
seed by seed (the same patient at both levels; 95 % t interval).  Per task
and level, the question a user who trains at a cheap level asks: is the
ranking of the two policies the same?  The reference policy's advantage
over the constant at this level (paired, 95 % t), and the change of that
advantage from the reference fidelity (a difference of paired differences,
seed by seed, 95 % t).  A level agrees when every interval of a difference
from the reference fidelity includes 0 and the ranking (better, worse, or
not told apart) is the same.  Also the cost: env steps per second and reset
time of each level (single env, this machine; the benchmark proper is
python -m studies.speed.bench_env).  Writes results/fidelity.md and
results/fidelity.json.

    python -m studies.tasks.fidelity [--split valid] [--n 100] [--tasks resistance,toxicity,collateral,hidden]
        [--n0 100]

``--n0 400`` or ``1600``: the same comparison on the tasks' size ids (``tissue_env.envs.size_id``), the
best constant the one set at 100 cells (``tissue_env.envs.catalog.best_constant``), written to
``fidelity_n<n0>.md`` / ``.json``.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from agents import ConstantDose, reference_policy
from studies import report
from tissue_env import cli
from tissue_env._files import write_json
from tissue_env.envs import TASK_SIZES, env_id, size_id
from tissue_env.envs.catalog import best_constant
from tissue_env.envs.config import FIDELITY
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import TEST_SEEDS, VALID_SEEDS, evaluate, outcomes, paired, returns, t_interval

SPLITS = {"valid": VALID_SEEDS, "test": TEST_SEEDS}


def by_seed(records):
    """{seed: return} of a list of episode records."""
    return {r["seed"]: r["return"] for r in records}


def change_of_advantage(a_level, b_level, a_ref, b_ref, level=0.95):
    """How much policy a's advantage over policy b changes from the reference
    fidelity to a cheaper level, seed by seed.

    :param a_level: records of policy a at the cheaper level
    :param b_level: records of policy b at the cheaper level
    :param a_ref: records of policy a at the reference fidelity
    :param b_ref: records of policy b at the reference fidelity
    :param level: the interval's confidence level
    :returns: the :class:`~tissue_env.evaluation.Interval` of
        ``(a_level - b_level) - (a_ref - b_ref)`` over the seeds all four share
    """
    maps = [by_seed(x) for x in (a_level, b_level, a_ref, b_ref)]
    common = sorted(set.intersection(*(set(m) for m in maps)))
    if not common:
        raise ValueError("change_of_advantage: the four sets of records share no seed")
    al, bl, ar, br = maps
    return t_interval([(al[s] - bl[s]) - (ar[s] - br[s]) for s in common], level)


def ranking(interval):
    """'better', 'worse' or 'not told apart': where a paired interval lies against 0."""
    if interval.lo > 0:
        return "better"
    if interval.hi < 0:
        return "worse"
    return "not told apart"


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
    ap.add_argument("--tasks", default="resistance,toxicity,collateral,hidden")
    ap.add_argument("--split", default="valid", choices=sorted(SPLITS),
                    help="patients: validation seeds (default; where choices are made) or test seeds")
    ap.add_argument("--n", type=int, default=100, help="patients: the first N of the split")
    ap.add_argument("--n0", type=int, default=TASK_SIZES[0], help=f"lesion size, one of {list(TASK_SIZES)}")
    args = cli.parse(ap, "-m studies.tasks.fidelity", argv)
    if not 2 <= args.n <= len(SPLITS[args.split]):
        ap.error(f"--n: {args.n}; allowed 2..{len(SPLITS[args.split])} (the size of the split)")
    if args.n0 not in TASK_SIZES:
        ap.error(f"--n0 = {args.n0} is invalid; allowed: one of {list(TASK_SIZES)}")
    return args


def fmt(iv, flag=True):
    """An interval as 'mean [lo, hi]', with ' **differs**' when it excludes 0 (``flag``)."""
    return f"{iv.mean:+.2f} [{iv.lo:+.2f}, {iv.hi:+.2f}]" + (" **differs**" if flag and not iv.lo <= 0 <= iv.hi
                                                             else "")


def run_study(args):
    out = Path(args.out)
    load0, c0 = os.getloadavg()[0], time.time()
    small = args.n0 == TASK_SIZES[0]
    disc = json.loads((out / "discrimination.json").read_text()) if small else {}
    seeds = list(SPLITS[args.split][: args.n])
    rows, ranks, dump, costs = [], [], {}, {}
    for name in report.progress(args.tasks.split(","), "tasks", unit="task"):
        task = env_id(name) if small else size_id(name, args.n0)
        best = disc[name]["row"]["best_constant"] if small else best_constant(name)
        pols = {"reference": (lambda cfg, task=task: reference_policy(task, cfg), "reference"),
                f"constant {tuple(round(x, 2) for x in best)}": (lambda cfg, d=best: ConstantDose(cfg, list(d)),
                                                                 "constant")}
        got = {}
        for pname, (fac, key) in pols.items():
            recs = {}
            for lv in FIDELITY:
                known = (disc[name].get(key) or []) if small else []
                if lv == "reference" and [r["seed"] for r in known] == seeds:
                    recs[lv] = known      # the discrimination study ran exactly these episodes already
                else:
                    recs[lv] = evaluate(fac, task, seeds, overrides={"fidelity": lv}, workers=args.workers)
            got[pname] = recs
            dump[f"{name}/{pname}"] = recs
            ref = recs["reference"]
            for lv, rec in recs.items():
                if (task, lv) not in costs:      # one speed measurement per task and level, not per policy
                    costs[task, lv] = cost(task, lv)
                rate, reset = costs[task, lv]
                t_end = np.mean([r["steps"] for r in rec])
                rows.append([task, pname, lv, str(t_interval(returns(rec))), outcomes(rec), f"{t_end:.1f}",
                             "-" if lv == "reference" else fmt(paired(rec, ref)), f"{rate:.0f}",
                             f"{1e3 * reset:.1f}"])
                report.say(" | ".join(str(x) for x in rows[-1]))
        (ra, a), (rb, b) = got.items()
        base = paired(a["reference"], b["reference"])
        for lv in FIDELITY:
            adv = paired(a[lv], b[lv])
            same = ranking(adv) == ranking(base)
            ranks.append([task, lv, fmt(adv, flag=False), ranking(adv),
                          "-" if lv == "reference" else fmt(change_of_advantage(a[lv], b[lv], a["reference"],
                                                                                b["reference"])),
                          "-" if lv == "reference" else ("yes" if same else "**no**")])
            report.say(" | ".join(str(x) for x in ranks[-1]))
    split = {"valid": "VALID_SEEDS (validation patients)", "test": "TEST_SEEDS (test patients)"}[args.split]
    title = "Fidelity levels against the reference, per task" + ("" if small else f", at {args.n0} cells")
    lines = report.header(title, args.command,
                          f"Patients: the first {args.n} of {split}, the same patients at every level. "
                          f"Levels: {json.dumps(FIDELITY)}.  Difference from reference = the level's return - "
                          "the reference fidelity's, paired seed by seed (95 % t interval).  Speed: one env, this "
                          "machine, raise doses at 0.5, 100 steps after 5; reset: mean of 20; measured beside "
                          f"whatever else ran: load average (1 min) {load0:.2f} at the start, "
                          f"{os.getloadavg()[0]:.2f} at the end, {(time.time() - c0) / 60:.1f} min.")
    lines += report.table(["task", "policy", "fidelity", "return", "outcomes", "mean steps",
                           "difference from reference (paired)", "env steps/s", "reset ms"], rows)
    lines += ["", "Does a cheaper level rank the two policies as the reference fidelity does?  Advantage = the "
              "reference policy's return - the best constant's at that level, paired seed by seed (95 % t); "
              "ranking: the reference policy is better, worse or not told apart (the interval against 0); "
              "change = the advantage at the level - at the reference fidelity, seed by seed (95 % t).", ""]
    lines += report.table(["task", "fidelity", "advantage (reference policy - constant)", "ranking",
                           "change from reference fidelity", "same ranking"], ranks)
    name = "fidelity" if small else f"fidelity_n{args.n0}"
    report.write(out / f"{name}.md", lines, echo=True)
    write_json(out / f"{name}.json", {"split": args.split, "n": args.n, "n0": args.n0, "seeds": seeds,
                                      "records": dump})


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
