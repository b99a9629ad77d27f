"""The reference policy set for each lesion size: its main options chosen at the
size on training patients, then checked on validation patients beside the
reference transferred from 100 cells and the best constant dose.

    python -m studies.tasks.size_reference [--tasks hidden] [--sizes 400,1600] [--choose 20] [--n 20]
        [--workers 1]

Choice: per (task, size) every setting of :data:`GRIDS` (options of the task's
reference agent, ``agents.reference_policy``; the first setting is the
default, the one set at 100 cells) is scored on the first ``--choose``
training patients (``SPLITS["train"]``) at the reference fidelity; the setting
with the best mean return is chosen (a tie goes to the earlier one).  Check:
the chosen setting, the transferred default and the best constant dose
(``tissue_env.envs.catalog.best_constant``, set at 100 cells) on the first
``--n`` validation patients, paired seed by seed: chosen - transferred, and
chosen - best constant (does the task discriminate at that size once its
reference is set for it?).  The test patients are not used.  One sweep run per
(task, size, split, setting) in ``runs/size_reference/`` (``--runs``),
resumable.  Writes ``<out>/size_reference.md`` and ``.json``.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.envs import size_id
from tissue_env.envs.catalog import THERAPY_TASKS, best_constant
from tissue_env.evaluation import SPLITS, outcomes, paired, returns, t_interval
from tissue_env.sweep import Run, backend_kwargs, run_sweep

SCRIPT = "-m studies.tasks.size_reference"
SIZES = (400, 1600)
# per task: the reference's options tried at a size, the default (the 100-cell setting) first
GRIDS = {
    "resistance": ({}, {"stop_at": 1.0, "restart_at": 1.2}, {"stop_at": 1.2, "restart_at": 1.4}),
    "toxicity": ({}, {"margin": 0.8}, {"margin": 0.95}),
    "collateral": ({}, {"margin": 0.1}, {"protect": 0.9}, {"margin": 0.1, "protect": 0.9}),
    "hidden": ({}, {"cut": 0.03}, {"cut": 0.09}, {"margin": 0.3}, {"margin": 0.3, "cut": 0.03},
               {"margin": 0.3, "cut": 0.09}, {"predictor": "full"}, {"predictor": "full", "cut": 0.03},
               {"predictor": "full", "cut": 0.09}),
}


def tag(setting):
    """A setting as a run-key fragment (``default`` for the 100-cell one)."""
    return "_".join(f"{k}{v}" for k, v in sorted(setting.items())) or "default"


def episodes(config, seed):
    """One sweep run: one policy on one task at one size, every patient -> ``{"records", "seconds"}``.

    :param config: ``{"task", "n0", "seeds"}`` and ``"setting"`` (the reference's options) or ``"doses"``.
    :param seed: unused (the patients are ``config["seeds"]``).
    :returns: the records and the wall time per episode.
    """
    from agents import ConstantDose, reference_policy
    from tissue_env.evaluation import evaluate

    sid = size_id(config["task"], config["n0"])
    if "doses" in config:
        fac = lambda cfg: ConstantDose(cfg, config["doses"])   # noqa: E731
    else:
        fac = lambda cfg: reference_policy(sid, cfg, **config["setting"])   # noqa: E731
    c0 = time.perf_counter()
    recs = evaluate(fac, sid, config["seeds"])
    return {"records": recs, "seconds": (time.perf_counter() - c0) / len(recs)}


def choice_runs(args):
    """The runs that choose: every setting of the grid on the training patients, per task and size."""
    seeds = list(SPLITS["train"][: args.choose])
    return [Run(f"{t}-n{n}-train{args.choose}-{tag(s)}", {"task": t, "n0": n, "seeds": seeds, "setting": s})
            for t in args.tasks for n in args.sizes for s in GRIDS[t]]


def chosen(args, res):
    """The setting chosen per (task, size): the best mean return on the training patients.

    :returns: ``{(task, n0): (setting, {tag: mean return})}``.
    """
    out = {}
    for t in args.tasks:
        for n in args.sizes:
            means = {}
            for s in GRIDS[t]:
                got = res[f"{t}-n{n}-train{args.choose}-{tag(s)}"]
                if not got["ok"]:
                    raise RuntimeError(f"run {got['key']} failed: {got.get('error')}; rerun the study to retry it")
                means[tag(s)] = float(np.mean(returns(got["result"]["records"])))
            best = max(GRIDS[t], key=lambda s: (means[tag(s)], -GRIDS[t].index(s)))
            out[(t, n)] = (best, means)
    return out


def check_runs(args, picks):
    """The runs that check: chosen, transferred and best constant on the validation patients."""
    seeds = list(SPLITS["valid"][: args.n])
    out = []
    for (t, n), (best, _) in picks.items():
        base = {"task": t, "n0": n, "seeds": seeds}
        out.append(Run(f"{t}-n{n}-valid{args.n}-{tag({})}", {**base, "setting": {}}))
        if best:
            out.append(Run(f"{t}-n{n}-valid{args.n}-{tag(best)}", {**base, "setting": best}))
        doses = [round(float(x), 6) for x in best_constant(t)]
        out.append(Run(f"{t}-n{n}-valid{args.n}-constant{'_'.join(f'{x:g}' for x in doses)}",
                       {**base, "doses": doses}))
    return out


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, runs="runs/size_reference")
    ap.set_defaults(workers=1)
    ap.add_argument("--tasks", default="hidden", help="comma-separated task names")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated n0 (registered sizes)")
    ap.add_argument("--choose", type=int, default=20, help="training patients the setting is chosen on")
    ap.add_argument("--n", type=int, default=20, help="validation patients the choice is checked on")
    args = cli.parse(ap, SCRIPT, argv)
    args.backend, args.address, args.cpus_per_run = "local", None, 1
    args.tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in args.tasks if t not in THERAPY_TASKS]
    if bad or not args.tasks:
        ap.error(f"--tasks = {bad or args.tasks} is invalid; allowed: a comma-separated subset of "
                 f"{list(THERAPY_TASKS)}")
    try:
        args.sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        ap.error(f"--sizes = {args.sizes!r} is invalid; allowed: comma-separated integers among {list(SIZES)}")
    if not args.sizes or any(n not in SIZES for n in args.sizes):
        ap.error(f"--sizes = {args.sizes} is invalid; allowed: a subset of {list(SIZES)}")
    for name, n, split in (("--choose", args.choose, "train"), ("--n", args.n, "valid")):
        if not 1 <= n <= len(SPLITS[split]):
            ap.error(f"{name} = {n} is invalid; allowed: 1..{len(SPLITS[split])} ({split} patients)")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    return args


def run_study(args):
    c0 = time.time()
    sweep = dict(workers=args.workers, **backend_kwargs(args))
    picks = chosen(args, run_sweep(choice_runs(args), episodes, Path(args.runs), desc="choice", **sweep))
    todo = check_runs(args, picks)
    res = run_sweep(todo, episodes, Path(args.runs), desc="check", **sweep)
    rows, dump = [], {}
    for (t, n), (best, means) in picks.items():
        by = {r.key.split(f"valid{args.n}-", 1)[1]: res[r.key]["result"] for r in todo
              if r.config["task"] == t and r.config["n0"] == n}
        const = next(v for k, v in by.items() if k.startswith("constant"))["records"]
        moved, own = by[tag({})]["records"], by[tag(best)]["records"]
        d = paired(own, const)
        rows.append([t, n, tag(best), ", ".join(f"{k} {v:.1f}" for k, v in means.items()),
                     str(t_interval(returns(own))), str(t_interval(returns(moved))), str(t_interval(returns(const))),
                     str(paired(own, moved)), str(d) + (" **discriminates**" if d.lo > 0 else ""), outcomes(own)])
        dump[f"{t}-n{n}"] = {"chosen": best, "train_means": means, "valid": {"chosen": own, "transferred": moved,
                                                                              "best_constant": const}}
    lines = report.header(
        "The reference policy set for each lesion size", args.command,
        f"Choice: every setting of the task's grid (studies.tasks.size_reference.GRIDS; 'default' = the setting "
        f"set at 100 cells) on the first {args.choose} training patients at the size; the best mean return "
        f"chosen. Check: on the first {args.n} validation patients (the same seeds in every column), reference "
        f"fidelity. Returns: mean [95 % t interval]; differences paired seed by seed. The test patients are not "
        f"used. This call {time.time() - c0:.0f} s.")
    lines += report.table(["task", "n0", "chosen", "training means per setting", "chosen (valid)",
                           "transferred (valid)", "best constant (valid)", "chosen - transferred",
                           "chosen - best constant", "outcomes (chosen)"], rows)
    out = Path(args.out)
    report.write(out / "size_reference.md", lines, echo=True)
    from tissue_env._files import write_json

    write_json(out / "size_reference.json", {"command": args.command, "tasks": dump})
    return dump


def main(argv=None):
    return run_study(parse_args(argv))


if __name__ == "__main__":
    main()
