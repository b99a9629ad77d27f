"""Lesion size: every therapy task at n0 = 100, 400 and 1,600 cells (the size ids,
``tissue_env.envs.size_id``), scored by the policies that were set at 100 cells and
transferred as they are: no therapy, the task's best constant dose (chosen at 100 cells on
validation patients, ``tissue_env.envs.catalog.best_constant``), the reference policy
(``agents.reference_policy``, built for each size's configuration) and, with ``--trained``, the
protocol's trained agents (the long runs of ``--models``, trained at 100 cells; the row is the
mean over their training seeds, seed by seed) and, with ``--residual``, the
residual agents (``agents.residual``, trained at 100 cells, the reference
inside them built for each size).

    python -m studies.tasks.sizes [--tasks resistance,toxicity,collateral,hidden] [--sizes 100,400,1600]
        [--split valid] [--n 20] [--trained] [--models models/zoo] [--residual models/residual] [--workers 1]

Patients: the first ``--n`` of the split's seeds, the same patient seeds at every size
(``valid`` while the tasks' sizes are examined; ``test`` once, for the task cards).  One sweep
run per (task, size, policy) in ``runs/sizes/`` (``--runs``) (resumable).  Writes
``<out>/sizes.md`` (split ``test``) or ``<out>/sizes_valid.md`` and the records beside it:
per task and size the mean return [95 % t interval] of each policy, reference - best constant
(paired, seed by seed: does the task still discriminate at that size with the transferred
policies?), the outcomes, and the wall time per episode (one core, as measured; not a benchmark).
"""
from __future__ import annotations

import time
from pathlib import Path

from studies import report
from studies.benchmark.leaderboard import algo_mean
from tissue_env import cli
from tissue_env.envs import TASK_SIZES, size_id
from tissue_env.envs.catalog import THERAPY_TASKS, best_constant
from tissue_env.evaluation import SPLITS, outcomes, paired, returns, t_interval
from tissue_env.sweep import Run, backend_kwargs, run_sweep

SCRIPT = "-m studies.tasks.sizes"
POLICIES = ("no_therapy", "best_constant", "reference")


def episodes(config, seed):
    """One sweep run: a policy on one task at one size, every patient -> ``{"records", "seconds"}``.

    :param config: ``{"task", "n0", "policy", "seeds"}`` (a trained or residual policy also ``"model"``, its
        folder, and ``"model_sha"``, its fingerprint).
    :param seed: unused (the patients are ``config["seeds"]``).
    :returns: the records (``tissue_env.evaluation.run_episode``) and the wall time per episode.
    """
    from agents import ConstantDose, reference_policy
    from tissue_env.evaluation import evaluate

    task, sid = config["task"], size_id(config["task"], config["n0"])
    if config["policy"] in ("trained", "residual"):   # the spaces of every size are one
        from studies.benchmark.leaderboard import load_trained
        from tissue_env.envs.therapy_env import make_registered

        # a residual agent's reference is built for the size, as the reference row's is
        fac = load_trained({"model": config["model"], "residual": config["policy"] == "residual"}, sid,
                           base_config=make_registered(sid).unwrapped.config)
    elif config["policy"] == "reference":
        fac = lambda cfg: reference_policy(sid, cfg)   # noqa: E731
    else:
        dose = best_constant(task) if config["policy"] == "best_constant" else [0.0] * len(best_constant(task))
        fac = lambda cfg: ConstantDose(cfg, dose)   # noqa: E731
    c0 = time.perf_counter()
    recs = evaluate(fac, sid, config["seeds"])
    return {"records": recs, "seconds": (time.perf_counter() - c0) / len(recs)}


def runs(args):
    """The sweep's runs: one per (task, size, policy), every setting in its key.

    :param args: the parsed command line.
    :returns: the list of :class:`tissue_env.sweep.Run`.
    """
    seeds = list(SPLITS[args.split][: args.n])
    out = [Run(f"{task}-n{n}-{pol}-{args.split}{args.n}", {"task": task, "n0": n, "policy": pol, "seeds": seeds})
           for task in args.tasks for n in args.sizes for pol in POLICIES]
    if args.trained:
        from studies.benchmark.leaderboard import model_sha

        for kind, found in (("trained", trained_models(args.models, args.tasks)),
                            ("residual", residual_models(args.residual, args.tasks))):
            for task, dirs in found.items():
                # the model's fingerprint: a record computed for a model since retrained is not reused
                out += [Run(f"{task}-n{n}-{Path(d).name}-{args.split}{args.n}",
                            {"task": task, "n0": n, "policy": kind, "model": d, "seeds": seeds,
                             "model_sha": model_sha(d)})
                        for n in args.sizes for d in dirs]
    return out


def residual_models(root, tasks):
    """The residual agents per task (``agents.residual``, trained at 100 cells) under ``root``.

    :param root: their models' folder ('' or None: none).
    :param tasks: task names.
    :returns: ``{task: [model folders]}`` (tasks without them left out).
    """
    from studies.benchmark.leaderboard import models

    if not root:
        return {}
    return {t: [d for ds in labels.values() for d in ds] for t, labels in models(root).items() if t in tasks}


def trained_models(root, tasks):
    """The protocol's agents per task: the long runs (label ``<family>-long``) under ``root``.

    :param root: the zoo's models folder.
    :param tasks: task names.
    :returns: ``{task: [model folders]}`` (tasks without long runs left out).
    """
    from studies.benchmark.leaderboard import models
    from tissue_env.training.zoo import LONG_SUFFIX

    out = {}
    for task, labels in models(root).items():
        dirs = [d for label, ds in sorted(labels.items()) if label.endswith(LONG_SUFFIX) for d in ds]
        if task in tasks and dirs:
            out[task] = dirs
    return out


def table_rows(args, res, todo):
    """The report's rows and the records per task and size.

    :returns: ``(rows, dump)``.
    :raises RuntimeError: a run failed (named, with where its file is).
    """
    got, trained, residual = {}, {}, {}
    for r in todo:
        out = res.get(r.key)
        if out is None or not out["ok"]:
            raise RuntimeError(f"run {r.key} failed: {None if out is None else out.get('error')}; see its file in "
                               f"runs/sizes/ (rerun the study to retry it)")
        if r.config["policy"] in ("trained", "residual"):
            (trained if r.config["policy"] == "trained" else residual).setdefault(
                (r.config["task"], r.config["n0"]), []).append(out["result"]["records"])
        else:
            got[(r.config["task"], r.config["n0"], r.config["policy"])] = out["result"]
    rows, dump = [], {}
    for task in args.tasks:
        for n in args.sizes:
            recs = {p: got[(task, n, p)]["records"] for p in POLICIES}
            dump[f"{task}-n{n}"] = recs
            d = paired(recs["reference"], recs["best_constant"])
            row = [task, n] + [str(t_interval(returns(recs[p]))) for p in POLICIES] + [
                str(d) + (" **discriminates**" if d.lo > 0 else ""), outcomes(recs["reference"]),
                outcomes(recs["best_constant"]), " / ".join(f"{got[(task, n, p)]['seconds']:.2f}" for p in POLICIES)]
            for kind, found in (("trained", trained), ("residual", residual)) if args.trained else ():
                per = found.get((task, n))
                if per:
                    mean = algo_mean(per)
                    dump[f"{task}-n{n}"][kind] = per
                    row += [f"{t_interval(returns(mean))} ({len(per)} seeds)", str(paired(mean, recs["best_constant"])),
                            str(paired(mean, recs["reference"]))]
                else:
                    row += ["-", "-", "-"]
            rows.append(row)
    return rows, dump


def parse_tasks(ap, value):
    """A comma-separated ``--tasks`` as a list of therapy task names; anything else refused by ``ap.error``.

    :param ap: the argument parser.
    :param value: the option's string.
    :returns: the task names, in the order given.
    """
    tasks = [t for t in value.split(",") if t]
    bad = [t for t in tasks if t not in THERAPY_TASKS]
    if bad or not tasks:
        ap.error(f"--tasks = {bad or tasks} is invalid; allowed: a comma-separated subset of {list(THERAPY_TASKS)}")
    return tasks


def parse_seeds(ap, value):
    """A comma-separated ``--seeds`` as a list of training seeds (integers >= 0); anything else refused.

    :param ap: the argument parser.
    :param value: the option's string.
    :returns: the seeds.
    """
    try:
        seeds = [int(x) for x in value.split(",") if x]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0:
        ap.error(f"--seeds = {value!r} is invalid; allowed: comma-separated integers >= 0")
    return seeds


def tasks_and_sizes(ap, args, sizes):
    """Parse ``args.tasks`` and ``args.sizes`` (comma-separated) in place, refusing what is not allowed.

    :param ap: the argument parser (its ``error`` names the option, the value and what is allowed).
    :param args: the parsed namespace, with ``tasks`` and ``sizes`` still strings.
    :param sizes: the allowed sizes.
    """
    args.tasks = parse_tasks(ap, args.tasks)
    args.sizes = parse_sizes(ap, args.sizes, sizes)


def parse_sizes(ap, value, sizes):
    """``--sizes`` (comma-separated) as a list of ints, each one of ``sizes``; anything else is the parser's error.

    :param ap: the argument parser.
    :param value: the option's string.
    :param sizes: the allowed sizes.
    :returns: the sizes asked for, in order.
    """
    try:
        out = [int(x) for x in value.split(",")]
    except ValueError:
        ap.error(f"--sizes = {value!r} is invalid; allowed: comma-separated integers among {list(sizes)}")
    if not out or any(n not in sizes for n in out):
        ap.error(f"--sizes = {out} is invalid; allowed: a subset of {list(sizes)}")
    return out


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, runs="runs/sizes")
    ap.set_defaults(workers=1)
    ap.add_argument("--tasks", default=",".join(THERAPY_TASKS), help="comma-separated task names")
    ap.add_argument("--sizes", default=",".join(str(n) for n in TASK_SIZES), help="comma-separated n0")
    ap.add_argument("--split", choices=("valid", "test"), default="valid")
    ap.add_argument("--n", type=int, default=20, help="patients: the first N of the split's seeds")
    ap.add_argument("--trained", action="store_true", help="also the protocol's trained agents (the long runs)")
    ap.add_argument("--models", default="models/zoo", help="the trained models (python -m tissue_env.training.zoo)")
    ap.add_argument("--residual", default="", help="with --trained, also the residual agents under this folder "
                    "(e.g. models/residual; python -m studies.benchmark.residual)")
    args = cli.parse(ap, SCRIPT, argv)
    args.backend, args.address, args.cpus_per_run = "local", None, 1
    tasks_and_sizes(ap, args, TASK_SIZES)
    if not 1 <= args.n <= len(SPLITS[args.split]):
        ap.error(f"--n = {args.n} is invalid; allowed: 1..{len(SPLITS[args.split])} ({args.split} patients)")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    return args


def main(argv=None):
    args = parse_args(argv)
    out = Path(args.out)
    todo = runs(args)
    res = run_sweep(todo, episodes, Path(args.runs), workers=args.workers, desc="size runs",
                    match=("model_sha",), **backend_kwargs(args))
    rows, dump = table_rows(args, res, todo)
    name = "sizes" if args.split == "test" else "sizes_valid"
    lines = report.header(
        "The therapy tasks at 100, 400 and 1,600 cells, with the policies set at 100", args.command,
        f"Patients: the first {args.n} of the {args.split} seeds, the same seeds at every size; episodes at the "
        f"reference fidelity. Policies transferred from 100 cells unchanged: the best constant dose chosen at 100 "
        f"cells on validation patients, and the reference policy built for each size's configuration. Returns: "
        f"mean [95 % t interval]; reference - best constant paired seed by seed ('discriminates' where its "
        f"interval lies above 0). Seconds per episode: no therapy / best constant / reference, one process, on a "
        f"machine shared with other work (not a benchmark).")
    head = ["task", "n0", "no therapy", "best constant", "reference", "reference - best constant",
            "outcomes (reference)", "outcomes (best constant)", "s / episode"]
    if args.trained:
        head += ["trained (mean over seeds)", "trained - best constant", "trained - reference",
                 "residual (mean over seeds)", "residual - best constant", "residual - reference"]
    lines += report.table(head, rows)
    report.write(out / f"{name}.md", lines, echo=True)
    from tissue_env._files import write_json

    write_json(out / f"{name}.json", {"command": args.command, "seeds": list(SPLITS[args.split][: args.n]),
                                      "records": dump})
    return rows


if __name__ == "__main__":
    main()
