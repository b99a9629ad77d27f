"""The protocol's agent on the second, fresh test set (``TEST2_SEEDS``),
beside its result on the first (results/leaderboard.json).

    python -m studies.benchmark.fresh_test [--tasks toxicity] [--n 100] [--workers 2] [--models models/zoo]
        [--residual models/residual]

Why: the long toxicity runs were first scored on ``TEST_SEEDS`` with their
checkpoints chosen on 30 validation patients (2026-12-22, commit 688dcdf:
not told apart from the best constant); the two-stage checkpoint choice
came after that (a59fc35) and the runs were retrained with it.  A rule
changed after its test result was seen is checked on patients no choice has
met: ``TEST2_SEEDS`` (tissue_env/envs/patients.py, drawn 2026-12-24,
frozen; docs/benchmark.md, "Protocol").  Nothing here chooses anything:
the agents are the leaderboard's (per task the long runs of the family
chosen on validation, ``<family>-long``, and the residual agents of
``--residual``, ``PPO-norm-residual``: the protocol's two candidates,
results/protocol_choice.md; every training seed and their mean seed by seed)
with the no-therapy, best-constant (results/discrimination.json)
and reference baselines, each run once on the first ``--n`` of
``TEST2_SEEDS`` at the reference fidelity.  Paired differences against the
best constant and the reference are seed by seed (95 % t intervals), as the
leaderboard's; score 0 = no therapy, 1 = the reference.  Each (task, agent)
is a run of ``tissue_env.sweep`` (runs/fresh_test/, keyed by the
model's fingerprint), so the study resumes.  Writes
results/fresh_test.{md,json}.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from studies import report
from studies.benchmark.leaderboard import (
    TASKS,
    load_trained,
    model_config,
    models,
    rows_for,
    scripted_agent,
    task_records,
)
from tissue_env import cli
from tissue_env.envs import env_id as task_id
from tissue_env.envs.patients import TEST2_SEEDS
from tissue_env.training.zoo import LONG_SUFFIX

SCRIPT = "-m studies.benchmark.fresh_test"
BASELINES = ("no_therapy", "best_constant", "reference")


def evaluate_one(config, seed):
    """One sweep run: an agent on the first ``config["n"]`` of TEST2_SEEDS -> its records."""
    from tissue_env.evaluation import evaluate

    task, n = config["task"], int(config["n"])
    if not 1 <= n <= len(TEST2_SEEDS):
        raise ValueError(f"n: {n}; allowed 1..{len(TEST2_SEEDS)} (the size of TEST2_SEEDS)")
    seeds = list(TEST2_SEEDS[:n])
    tid = task_id(task)
    c0 = time.perf_counter()
    if "model" in config:
        rec = evaluate(load_trained(config, tid), tid, seeds, n_envs=4, workers=1)
    else:
        fac, over = scripted_agent(task, config["agent"], config["results"])
        rec = evaluate(fac, tid, seeds, overrides=over)
    return {"records": rec, "seconds": time.perf_counter() - c0}


def runs(tasks, n, results, model_root, residual_root=None):
    """The sweep's runs: the baselines, every long run of each task and, where ``residual_root`` is given,
    every residual agent under it (the protocol's two candidates, results/protocol_choice.md).

    :param tasks: the task names.
    :param n: how many of TEST2_SEEDS.
    :param results: the folder of discrimination.json (the best constants).
    :param model_root: the zoo's models.
    :param residual_root: the residual agents' models, or None.
    :returns: the list of :class:`tissue_env.sweep.Run`.
    """
    from tissue_env.sweep import Run

    found = [(models(model_root), False)] + ([(models(residual_root), True)] if residual_root else [])
    out = []
    for t in tasks:
        for a in BASELINES:
            out.append(Run(f"{t}-{a}-test2-n{n}", {"task": t, "agent": a, "n": n, "results": results}))
        for zoo, is_residual in found:
            for label, dirs in sorted(zoo.get(t, {}).items()):
                if not is_residual and not label.endswith(LONG_SUFFIX):
                    continue
                for d in dirs:
                    out.append(Run(f"{t}-{Path(d).name}-test2-n{n}",
                                   model_config(t, label, d, is_residual, n=n, results=results)))
    return out


def first_set(results, task, agents):
    """{agent: row} of results/leaderboard.json (the first test set) for ``agents``; {} without the file."""
    path = Path(results) / "leaderboard.json"
    if not path.exists():
        return {}
    rows = json.loads(path.read_text())
    if not isinstance(rows, list):
        raise ValueError(f"{path}: a list of leaderboard rows expected, got {type(rows).__name__}")
    return {r.get("agent"): r for r in rows if isinstance(r, dict) and r.get("task") == task
            and r.get("agent") in agents}


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/fresh_test")
    ap.add_argument("--tasks", default="toxicity", help=f"comma-separated, of {','.join(TASKS)} (default: toxicity)")
    ap.add_argument("--n", type=int, default=100, help=f"patients: the first N of TEST2_SEEDS (1..{len(TEST2_SEEDS)})")
    ap.add_argument("--models", default="models/zoo", help="trained models (python -m tissue_env.training.zoo)")
    ap.add_argument("--residual", default="models/residual",
                    help="residual agents (python -m studies.benchmark.residual); '' for none")
    ap.add_argument("--discrimination", default="results", help="folder of discrimination.json (the best constants) "
                    "and of leaderboard.json (the first test set's rows)")
    args = cli.parse(ap, SCRIPT, argv)
    args.tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in args.tasks if t not in TASKS]
    if bad:
        ap.error(f"--tasks: {bad} unknown; allowed: {list(TASKS)}")
    if not 1 <= args.n <= len(TEST2_SEEDS):
        ap.error(f"--n: {args.n}; allowed 1..{len(TEST2_SEEDS)} (the size of TEST2_SEEDS)")
    return args


def main(argv=None):
    from tissue_env.sweep import backend_kwargs, run_sweep

    args = parse_args(argv)
    out = Path(args.out)
    todo = runs(args.tasks, args.n, args.discrimination, args.models, args.residual or None)
    c0 = time.time()
    res = run_sweep(todo, evaluate_one, Path(args.runs), workers=args.workers, desc="fresh test",
                    match=("model_sha",), **backend_kwargs(args))
    wall = time.time() - c0
    rows, failed = [], []
    for t in args.tasks:
        per, pooled = task_records(t, todo, res, failed)
        if all(b in per for b in BASELINES):
            rows += rows_for(t, per, pooled)
    table = []
    for t in args.tasks:
        rs = [r for r in rows if r["task"] == t]
        old = first_set(args.discrimination, t, {r["agent"] for r in rs})
        for r in rs:
            o = old.get(r["agent"], {})
            table.append([task_id(t), r["agent"], r["return"], r["paired"], r["minus_reference"],
                          f"{r['failure'][0]} of {sum(r['outcomes'].values())}",
                          o.get("return", "-"), o.get("paired", "-"), o.get("minus_reference", "-")])
    lines = report.header(
        "The protocol's agent on a fresh test set", args.command,
        f"Patients: the first {args.n} of `tissue_env.envs.patients.TEST2_SEEDS` (200000-200199, drawn 2026-12-24, "
        "frozen, used for nothing else), reference fidelity, deterministic actions; the agents and baselines of "
        "the leaderboard, nothing chosen here.  Return: mean [95 % t interval]; paired differences seed by seed "
        "(95 % t): agent - best constant, agent - reference; an algorithm's row averages its training seeds seed "
        "by seed, its failures count every seed's episodes.  The last three columns are the same agent's row on "
        "the first test set (results/leaderboard.json, TEST_SEEDS[:100]), where the long toxicity runs' "
        f"checkpoint rule was chosen after their first test scores (docs/benchmark.md).  Wall time {wall / 60:.1f} "
        "min of evaluation in this call.")
    lines += report.table(["task", "agent", "return", "minus best constant", "minus reference", "failed",
                           "first set: return", "first set: minus best constant", "first set: minus reference"],
                          table)
    if failed:
        lines += ["", "Runs that failed: " + "; ".join(f"{k}: {str(e).splitlines()[-1]}" for k, e in failed)]
    report.write(out / "fresh_test.md", lines, echo=True)
    tmp = out / "fresh_test.json.tmp"
    tmp.write_text(json.dumps({"command": args.command, "n": args.n, "seeds": "TEST2_SEEDS", "rows": rows},
                              indent=1, default=float))
    tmp.replace(out / "fresh_test.json")
    return rows


if __name__ == "__main__":
    main()
