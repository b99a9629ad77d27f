"""The protocol's agent per task: the long runs of the chosen family or the
residual agents, whichever does better on all the validation patients.

    python -m studies.benchmark.choose_protocol [--models models/zoo] [--residual models/residual]
        [--family-choice results/family_choice.json] [--replicates 1] [--first-replicate 0] [--workers 2]

Candidates per task: ``<family>-long`` (models/zoo, the family chosen by
``studies.benchmark.choose_family``) and ``PPO-norm-residual``
(models/residual, ``studies.benchmark.residual``).  Each training seed's kept
model (``final.zip``) is scored on all 100 ``VALID_SEEDS`` at the reference
fidelity, deterministic actions; a candidate's score is the mean over its
training seeds of those 100-patient means, and the higher one is the task's
protocol agent (a tie keeps the long runs).  Where a model's ``final.json`` already holds that number (the
second stage of its checkpoint choice scored the kept checkpoint on the same
100 patients: ``selected.rescored``, the entry at ``selected.steps``) it is
read (a model chosen on noise replicates, ``selected.rescore_replicates``:
the mean over them, which the source column names); the others are evaluated here,
or with ``--replicates R --first-replicate F`` every model on noise replicates F..F+R-1 of
every patient (luck past what the checkpoint choices saw: a stored score rode the luck its
checkpoint was chosen for, which on resistance is worth ~8), one episode at a time as that stage
does (a policy network's batched ``predict`` rounds differently: the toxicity
long run s3 scores -3.0025 batched four at a time against -3.0340 one at a
time on the same 100 patients), in ``tissue_env.sweep`` runs in
``runs/protocol_choice``, keyed by the model's fingerprint, so the study
resumes and a retrained model is scored again).  The column "source" says
which.  No test patient is used.  Writes results/protocol_choice.{md,json};
the leaderboard's headline row follows ``chosen``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from studies import report
from studies.benchmark.leaderboard import TASKS, evaluate_one, model_config, models
from tissue_env import cli
from tissue_env._files import write_json
from tissue_env.training.zoo import LONG_SUFFIX

SCRIPT = "-m studies.benchmark.choose_protocol"
RESIDUAL = "PPO-norm-residual"


def stored_score(folder, seeds):
    """The kept checkpoint's mean on ``seeds`` as the model's ``final.json`` records it, or None.

    :param folder: a trained model's folder.
    :param seeds: the validation patients (the first and last must be the ``rescore_seeds`` recorded).
    :returns: the mean return, or None where final.json has no rescored entry for the kept checkpoint on
        those patients.
    """
    try:
        meta = json.loads((Path(folder) / "final.json").read_text())
        sel = meta["selected"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SystemExit(f"{folder}/final.json: unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(sel, dict) or list(sel.get("rescore_seeds") or []) != [seeds[0], seeds[-1]]:
        return None
    hit = [e for e in sel.get("rescored") or [] if isinstance(e, dict) and e.get("steps") == sel.get("steps")]
    return float(hit[0]["mean"]) if hit else None


def stored_source(folder):
    """How a stored score was measured, for the table's source column: ``final.json``, or with the noise
    replicates its choice played per patient, ``final.json (R replicates)``.

    :param folder: a trained model's folder whose score was read by :func:`stored_score`.
    :returns: the label.
    """
    sel = json.loads((Path(folder) / "final.json").read_text())["selected"]
    reps = sel.get("rescore_replicates", 1)
    return "final.json" + (f" ({reps} replicates)" if isinstance(reps, int) and reps > 1 else "")


def candidates(task, family, zoo, residual):
    """``{label: [model folders]}`` of the task's two candidates (a label without models is left out).

    :param task: the task name.
    :param family: the family chosen on validation for the task.
    :param zoo: :func:`~studies.benchmark.leaderboard.models` of the zoo.
    :param residual: the same of the residual models.
    :returns: the candidates.
    """
    out = {}
    long = zoo.get(task, {}).get(family + LONG_SUFFIX)
    if long:
        out[family + LONG_SUFFIX] = long
    if residual.get(task, {}).get(RESIDUAL):
        out[RESIDUAL] = residual[task][RESIDUAL]
    return out


def choose(scores):
    """The candidate with the highest mean over its seeds (a tie keeps the first: the long runs, the incumbent).

    :param scores: ``{label: [per-seed means]}``.
    :returns: ``(label, {label: mean})``; label None where nothing was scored.
    """
    means = {lab: float(np.mean(v)) for lab, v in scores.items() if v}
    return (max(means, key=means.get) if means else None), means


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/protocol_choice")
    ap.add_argument("--models", default="models/zoo", help="the zoo's models (the long runs)")
    ap.add_argument("--residual", default="models/residual", help="the residual agents' models")
    ap.add_argument("--family-choice", default="results/family_choice.json", help="the family chosen per task")
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--replicates", type=int, default=1,
                    help="noise replicates per validation patient, replicates F..F+R-1 (F: --first-replicate); "
                         "unless R = 1 and F = 0, every model is evaluated on them and no stored score is read")
    ap.add_argument("--first-replicate", type=int, default=0,
                    help="the first replicate played: one past those the checkpoint choices saw gives luck no "
                         "choice rode (the residual agents' saw 0-3, the long runs' 0)")
    args = cli.parse(ap, SCRIPT, argv)
    args.tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in args.tasks if t not in TASKS]
    if bad:
        ap.error(f"--tasks: {bad} unknown; allowed: {list(TASKS)}")
    if not 1 <= args.replicates <= 100:
        ap.error(f"--replicates = {args.replicates} is invalid; allowed: an integer in [1, 100]")
    if args.first_replicate < 0:
        ap.error(f"--first-replicate = {args.first_replicate} is invalid; allowed: an integer >= 0")
    args.fresh_luck = args.replicates > 1 or args.first_replicate > 0
    return args


def main(argv=None):
    from tissue_env.evaluation import VALID_SEEDS
    from tissue_env.sweep import Run, backend_kwargs, run_sweep

    args = parse_args(argv)
    try:
        family = json.loads(Path(args.family_choice).read_text())["chosen"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SystemExit(f"{args.family_choice}: the family choice is unreadable ({e}); "
                         "run python -m studies.benchmark.choose_family first") from None
    seeds = list(VALID_SEEDS)
    zoo, residual = models(args.models), models(args.residual)
    cands = {t: candidates(t, family.get(t, ""), zoo, residual) for t in args.tasks}
    stored, todo = {}, []
    for t, by in cands.items():
        for lab, dirs in by.items():
            for d in dirs:
                s = None if args.fresh_luck else stored_score(d, seeds)
                if s is not None:
                    stored[d] = s
                    continue
                cfg = model_config(t, lab, d, lab == RESIDUAL, test=len(seeds), split="valid",
                                   n_envs=None)   # serial, as final.json's scores
                key = f"{t}-{Path(d).name}-valid{len(seeds)}"
                if args.fresh_luck:
                    cfg.update(replicates=args.replicates, first_replicate=args.first_replicate)
                    key += f"-rep{args.first_replicate}-{args.first_replicate + args.replicates - 1}"
                todo.append(Run(key, cfg))
    res = run_sweep(todo, evaluate_one, Path(args.runs), workers=args.workers, desc="validation",
                    match=("model_sha",), **backend_kwargs(args))
    evaluated = {r.config["model"]: float(np.mean([x["return"] for x in res[r.key]["result"]["records"]]))
                 for r in todo if res.get(r.key, {}).get("ok")}
    missing = [r.key for r in todo if r.config["model"] not in evaluated]
    if missing:
        raise SystemExit(f"validation runs {missing} failed; rerun to retry them")
    rows, js = [], {"command": args.command, "valid_seeds": [seeds[0], seeds[-1]], "scores": {}, "chosen": {}}
    if args.fresh_luck:
        js["replicates"] = [args.first_replicate, args.first_replicate + args.replicates - 1]
    for t, by in cands.items():
        per = {lab: [stored.get(d, evaluated.get(d)) for d in dirs] for lab, dirs in by.items()}
        best, means = choose(per)
        if best is None:
            continue
        here = "evaluated" + (f" (replicates {args.first_replicate}-{args.first_replicate + args.replicates - 1})"
                              if args.fresh_luck else "")
        src = {lab: [stored_source(d) if d in stored else here for d in dirs] for lab, dirs in by.items()}
        js["chosen"][t] = best
        js["scores"][t] = {lab: {"mean": means[lab], "per_seed": per[lab], "source": src[lab]} for lab in by}
        for lab in sorted(by, key=lambda k: -means[k]):
            rows.append([t, lab, len(by[lab]), f"{means[lab]:.2f}", " ".join(f"{x:.2f}" for x in per[lab]),
                         ", ".join(f"{src[lab].count(k)} {k}" for k in dict.fromkeys(src[lab])),
                         "**chosen**" if lab == best else ""])
    out = Path(args.out)
    write_json(out / "protocol_choice.json", js, indent=1)
    lines = report.header(
        "The protocol's agent per task, chosen on validation patients", args.command,
        f"Candidates: the long runs of the family chosen on validation ({args.family_choice}) and the residual "
        f"agents ({args.residual}). Each training seed's kept model on all {len(seeds)} validation patients "
        f"(VALID_SEEDS {seeds[0]}..{seeds[-1]}), reference fidelity, deterministic actions; the candidate's "
        "score is the mean over its seeds. Source: the kept checkpoint's score as its final.json records it (the "
        "second stage of its checkpoint choice, same patients; a choice made on noise replicates says how many, and "
        "its score is the mean over them: the same expectation, less luck), or evaluated here"
        + (f" on noise replicates {args.first_replicate}-{args.first_replicate + args.replicates - 1} of every "
           "patient (tissue_env.evaluation.run_episode's replicate; no stored score read: those rode the luck the "
           "checkpoints were chosen on)" if args.fresh_luck else "")
        + ". No test patient is used.")
    lines += report.table(["task", "agent", "training seeds", "validation mean", "per seed", "source", ""], rows)
    lines += ["", "Chosen: " + ", ".join(f"{t}: {a}" for t, a in js["chosen"].items())]
    report.write(out / "protocol_choice.md", lines, echo=True)
    return js


if __name__ == "__main__":
    main()
