"""Which agent family gets the long budget, per task: chosen on validation
patients only.

    python -m studies.benchmark.choose_family [--models models/zoo] [--valid 30] [--workers 1]

Every trained model under ``--models`` (the zoo's stated-budget runs:
PPO, PPO-norm, SAC, RecurrentPPO, and the larger-budget PPOx4, SACx2) is
evaluated on the first ``--valid`` of ``tissue_env.evaluation.VALID_SEEDS`` at
the reference fidelity; a family's score on a task is the mean return over
its training seeds and episodes; the family (the algorithm, a budget
suffix ``xN`` dropped) of the best-scoring label is the task's choice for
``train_zoo.py --long``.  Self-play PPO is scored but not a candidate (its
runs are a two-agent game, not the single-agent task the long runs train
on).  The long runs (``<family>-long``) are not scored: they are what the
choice is for.  A stored score is reused only for the model it scored
(matched on :func:`~studies.benchmark.leaderboard.model_sha`): a retrained
run is scored again.  Writes results/family_choice.{md,json}; test patients
are not used.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from studies import report
from studies.benchmark.leaderboard import TASKS, evaluate_one, model_sha, models
from tissue_env import cli
from tissue_env.training.zoo import LONG_SUFFIX

SCRIPT = "-m studies.benchmark.choose_family"
NOT_CANDIDATES = ("SelfPlayPPO",)


def family(label):
    """The algorithm behind a label: ``PPOx4`` -> ``PPO``, ``PPO-norm`` stays."""
    return re.sub(r"x[0-9.]+$", "", label)


def main(argv=None):
    from tissue_env.evaluation import VALID_SEEDS, t_interval
    from tissue_env.sweep import Run, backend_kwargs, run_sweep

    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/family_choice")
    ap.add_argument("--models", default="models/zoo")
    ap.add_argument("--valid", type=int, default=30, help="validation seeds (the first N of VALID_SEEDS)")
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = cli.parse(ap, SCRIPT, argv)
    tasks = [t for t in args.tasks.split(",") if t]
    found = {t: {lab: dirs for lab, dirs in by.items() if not lab.endswith(LONG_SUFFIX)}
             for t, by in models(args.models).items()}
    todo = [Run(f"{t}-{Path(d).name}-valid{args.valid}",
                {"task": t, "agent": lab, "label": lab, "model": d, "model_sha": model_sha(d), "test": args.valid,
                 "split": "valid"})
            for t in tasks for lab, dirs in sorted(found.get(t, {}).items()) for d in dirs]
    res = run_sweep(todo, evaluate_one, Path(args.runs), workers=args.workers,
                    desc="validation", match=("model_sha",), **backend_kwargs(args))
    rows, chosen, js = [], {}, {"command": args.command, "valid_seeds": [VALID_SEEDS[0], VALID_SEEDS[args.valid - 1]],
                                "scores": {}}
    for t in tasks:
        by_label = {}
        for r in todo:
            if r.config["task"] == t and "result" in res.get(r.key, {}):
                by_label.setdefault(r.config["label"], []).extend(x["return"] for x in res[r.key]["result"]["records"])
        scored = {lab: t_interval(v) for lab, v in by_label.items()}
        best = max((lab for lab in scored if family(lab) not in NOT_CANDIDATES), key=lambda lab: scored[lab].mean,
                   default=None)
        if best is not None:
            chosen[t] = family(best)
        js["scores"][t] = {lab: {"mean": iv.mean, "lo": iv.lo, "hi": iv.hi, "n": iv.n,
                                 "seeds": len(found[t][lab])} for lab, iv in scored.items()}
        for lab, iv in sorted(scored.items(), key=lambda kv: -kv[1].mean):
            rows.append((t, lab, len(found[t][lab]), str(iv), "**chosen**" if lab == best else ""))
    js["chosen"] = chosen
    out = Path(args.out)
    (out / "family_choice.json").write_text(json.dumps(js, indent=1))
    lines = report.header("Agent family per task, chosen on validation patients", args.command,
                          f"Every model under `{args.models}` on the first {args.valid} validation seeds",
                          "(`tissue_env.evaluation.VALID_SEEDS`), reference fidelity, deterministic actions; mean",
                          "return over training seeds and episodes [95 % t interval]. The chosen family",
                          f"(best label, budget suffix dropped; not {', '.join(NOT_CANDIDATES)}) is what",
                          "`python -m tissue_env.training.zoo --long` trains. No test patient is used.")
    lines += report.table(["task", "agent", "training seeds", "validation return", ""], rows)
    lines += ["", "Chosen: " + ", ".join(f"{t}: {a}" for t, a in chosen.items())]
    report.write(out / "family_choice.md", lines, echo=True)
    return js


if __name__ == "__main__":
    main()
