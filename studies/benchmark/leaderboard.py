"""The therapy benchmark's leaderboard: every baseline and every trained
agent on every task, on the same held-out seeds.

    python -m studies.benchmark.leaderboard [--train] [--test 100] [--tasks ...] [--workers 2]
        [--models models/zoo] [--scripted-only]

Protocol (``tissue_env.evaluation``): each agent runs the first ``--test`` of
``TEST_SEEDS`` at the reference fidelity, deterministic actions; paired
differences are seed by seed against the task's best constant dose (the
constant chosen on ``TRAIN_SEEDS`` by the grid of results/discrimination.md,
read from results/discrimination.json, or found again here if that file is
missing); normalised score: 0 = no therapy, 1 = the task's oracle where one
is defined, else its reference policy.  Outcome rates carry 95 % Wilson
intervals.  Baselines: no therapy, full dose, the best constant, a threshold
rule (bang-bang with hysteresis on the tumour burden: on above 1.2 f0, off
below 0.8 f0), the mean-field predictor as a controller (re-decides every step
from the observed shape), the no-growth-mixture predictor (exact-observation
tasks; on the hidden task it drives the reference's dose), the reference
policy and the oracle.  Trained agents: every model under ``--models``
(``python -m tissue_env.training.zoo``; ``--train`` runs it first, resumably), one
row per algorithm (the mean over its training seeds, episode by episode, so
that the paired difference is that of the algorithm) and one per training
seed.  Each (task, agent) is a run of ``tissue_env.sweep``
(runs/leaderboard/): an interrupted leaderboard resumes, and a
retrained model (another final.zip: its fingerprint is in the run's config,
:func:`model_sha`) is evaluated again instead of reusing the old result.  Writes
results/leaderboard.{md,json,png} and results/learning_curves.png.

Adding an agent: write a class with SB3's ``predict(obs, state,
episode_start, deterministic) -> (action, state)`` and call
``tissue_env.evaluation.evaluate(agent, task_id)``; ``summary(records,
baseline=...)`` gives the row.
"""
from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np

from studies import report
from studies.benchmark import rl_report
from tissue_env import cli
from tissue_env.envs.catalog import THERAPY_TASKS, best_constant, task_id
from tissue_env.evaluation import Interval, evaluate, outcomes, paired, returns, seed_mean, summary, t_interval, wilson
from tissue_env.training.zoo import LONG_SUFFIX

SCRIPT = "-m studies.benchmark.leaderboard"
TASKS = THERAPY_TASKS
SCRIPTED = ("no_therapy", "full_dose", "best_constant", "threshold", "mean_field", "mixture", "reference", "oracle")


DEFAULT_RESIDUAL = "models/residual"   # the protocol's residual agents: their rows need no folder named
FAILED = ("fixed", "progression", "toxicity", "collapse", "error")   # the outcomes the "failed" columns count


def scripted_agent(task, name, results="results"):
    """(factory, overrides) of a baseline, or None where it does not apply."""
    from agents import ConstantDose, MeanField, MixturePredictor, Threshold, reference_policy
    from tissue_env.envs.therapy_env import make_registered

    tid = task_id(task)
    cfg = make_registered(tid).config
    k = len(cfg.therapies)
    exact = cfg.observation != "biopsy"
    if name == "no_therapy":
        return lambda c: ConstantDose(c, [0.0] * k), None
    if name == "full_dose":
        return lambda c: ConstantDose(c, [1.0] * k), None
    if name == "best_constant":
        d = best_constant(task)
        return lambda c: ConstantDose(c, d), None
    if name == "threshold":
        f0 = cfg.f0 + getattr(cfg, "f_resistant", 0.0)
        return lambda c: Threshold(c, f_on=min(1.0, 1.2 * f0), f_off=0.8 * f0, therapies=tuple(range(k))), None
    if name == "mean_field":
        return (lambda c: MeanField(c), None) if exact else None
    if name == "mixture":
        if not exact:   # on the biopsy task the predictor-driven controller is the reference itself
            return None
        return lambda c: MixturePredictor(c, levels=5 if k <= 2 else 3), None
    if name == "reference":
        return lambda c: reference_policy(tid, c), None
    if name == "oracle":
        from studies.tasks.discrimination import oracle

        return oracle(task)
    raise ValueError(f"agent {name!r} unknown; allowed: {SCRIPTED}")


def models(root):
    """{task: {algo: [model dirs]}} of the trained models under ``root``."""
    out = {}
    for meta in sorted(Path(root).glob("*/*/final.json")):
        m = json.loads(meta.read_text())
        if (meta.parent / "final.zip").exists():
            out.setdefault(m["task"], {}).setdefault(m.get("label", m["algo"]), []).append(str(meta.parent))
    return out


def curve_split(meta):
    """The patient split a model's learning curve (and so its checkpoint) was scored on, from its final.json;
    runs trained before the validation split do not say, and scored test seeds."""
    return meta.get("curve_split", "test")


def split_note(zoo):
    """The headline's sentence on how the stated-budget rows were chosen, from each model's :func:`curve_split`."""
    stated = [d for per in zoo.values() for label, dirs in per.items() if not label.endswith(LONG_SUFFIX)
              for d in dirs]
    old = [d for d in stated if curve_split(json.loads((Path(d) / "final.json").read_text())) != "valid"]
    if not stated:
        return ""
    if not old:
        return (f"The {len(stated)} stated-budget models below chose their checkpoints on validation patients too, "
                "at the budgets their training lines state.")
    names = ", ".join(f"{Path(d).parent.name}/{Path(d).name}" for d in old)
    return (f"{len(old)} of the {len(stated)} stated-budget models below predate the validation split (their "
            f"learning curves scored test seeds; docs/benchmark.md): {names}.")


TEST_NOTE = ("These test patients were scored before two changes of protocol: the long toxicity runs' two-stage "
             "checkpoint choice was adopted after their first scores here, and the residual agents (with the choice "
             "between them and the long runs) were built after the long runs fell below the reference here "
             "(docs/benchmark.md, protocol changelog); the second test set, TEST2_SEEDS, has met no choice "
             "(python -m studies.benchmark.fresh_test).")


def fresh_note(results, tasks):
    """The headline's lines on the fresh test set: the protocol's agent per task from results/fresh_test.json
    (``python -m studies.benchmark.fresh_test``), or nothing where that file is absent."""
    path = Path(results) / "fresh_test.json"
    if not path.exists():
        return []
    got = json.loads(path.read_text())
    if not isinstance(got, dict) or not isinstance(got.get("rows"), list):
        raise ValueError(f"{path}: a fresh_test report ({{'rows': [...]}}) expected")
    out = []
    for r in got["rows"]:
        agent = str(r.get("agent", ""))
        if r.get("task") in tasks and "(mean of" in agent:   # the study scores only candidates of the protocol
            out.append(f"- {task_id(r['task'])}, fresh test set (TEST2_SEEDS[:{got.get('n')}]): {agent} "
                       f"{r.get('paired')} against the best constant, {r.get('minus_reference')} against the "
                       f"reference (results/fresh_test.md).")
    return ["", *out] if out else []


def evaluate_one(config, seed):
    """One sweep run: an agent on a task's test seeds (``config["split"]``: another split's) -> its records
    (``config["replicates"]`` R and ``config["first_replicate"]`` F where given: each patient's noise replicates F
    to F+R-1, one episode at a time)."""
    from tissue_env.evaluation import SPLITS

    task, agent, n = config["task"], config["agent"], int(config["test"])
    seeds = list(SPLITS[config.get("split", "test")][:n])
    tid = task_id(task)
    c0 = time.perf_counter()
    reps = {k: int(config[k]) for k in ("replicates", "first_replicate") if k in config}
    if "model" in config:
        model = load_trained(config, tid)
        rec = evaluate(model, tid, seeds, n_envs=None if reps else config.get("n_envs", 4), workers=1, **reps)
    else:
        spec = scripted_agent(task, agent, config["results"])
        fac, over = spec
        rec = evaluate(fac, tid, seeds, overrides=over, **reps)
    return {"records": rec, "seconds": time.perf_counter() - c0}


def load_trained(config, env, base_config=None):
    """A trained model of a sweep config (:func:`model_config`), ready to ``predict``, torch held to its threads
    (``tissue_env.training.torch_threads``: the env lanes keep their cores).

    :param config: ``{"model": folder, "label", "residual"}``: a residual agent (``agents.residual``), the
        clinician of a ``SelfPlayPPO`` run, or any other zoo model (``agents.load_sb3``, checked against ``env``).
    :param env: the env id the model is scored on.
    :param base_config: a residual agent's TherapyConfig for its reference (None: its own task's, from its
        ``final.json``; a lesion size's config builds the reference for that size).
    :returns: the model.
    """
    from tissue_env.training import torch_threads

    torch_threads()
    folder = Path(config["model"])
    if config.get("residual"):   # a correction to the reference's doses
        from agents.residual import load_residual

        return load_residual(folder, config=base_config)
    if config.get("label", "").startswith("SelfPlayPPO"):   # the clinician of the zero-sum game, on the plain task
        from stable_baselines3 import PPO

        from tissue_env.training.zoo import SelfPlayClinician

        meta = json.loads((folder / "final.json").read_text())
        return SelfPlayClinician(PPO.load(folder / "final.zip", device="cpu"), len(meta["tumour_shifts"]))
    from agents import load_sb3

    return load_sb3(folder / "final.zip", env=env)


def model_sha(folder):
    """A trained model's fingerprint (SHA-256 of its final.zip, 16 hex digits): a leaderboard result computed
    for another final.zip (the run was retrained) is not reused."""
    import hashlib

    return hashlib.sha256((Path(folder) / "final.zip").read_bytes()).hexdigest()[:16]


def runs(tasks, test, results, model_root, scripted_only, residual_root=None):
    """The leaderboard's sweep runs: every baseline that applies, every model of the zoo and, where
    ``residual_root`` is given, every residual agent (``agents.residual``) under it.

    :param tasks: the task names.
    :param test: how many test seeds.
    :param results: the folder of discrimination.json (the best constants).
    :param model_root: the zoo's models.
    :param scripted_only: baselines only.
    :param residual_root: the residual agents' models, or None.
    :returns: the list of :class:`tissue_env.sweep.Run`.
    """
    from tissue_env.sweep import Run

    out = []
    trained = [] if scripted_only else [(models(model_root), False)]
    if residual_root is not None and not scripted_only:
        trained.append((models(residual_root), True))
    for t in tasks:
        for a in SCRIPTED:
            if scripted_agent(t, a, results) is not None:
                out.append(Run(f"{t}-{a}-n{test}", {"task": t, "agent": a, "test": test, "results": results}))
        for found, is_residual in trained:
            for algo, dirs in sorted(found.get(t, {}).items()):
                for d in dirs:
                    out.append(Run(f"{t}-{Path(d).name}-n{test}",
                                   model_config(t, algo, d, is_residual, test=test, results=results)))
    return out


def model_config(task, label, folder, residual, **extra):
    """A trained model's sweep config: its task, label, folder and fingerprint (:func:`model_sha`), and
    ``residual: True`` for a residual agent (loaded by ``agents.residual.load_residual``).

    :param task: the task name.
    :param label: the model's label (its family).
    :param folder: the model's folder.
    :param residual: whether it is a residual agent.
    :param extra: more config entries (the patients, say).
    :returns: the config dict.
    """
    cfg = {"task": task, "agent": Path(folder).name, "label": label, "model": folder, "model_sha": model_sha(folder),
           **extra}
    if residual:
        cfg["residual"] = True
    return cfg


def add_scores(scores, task, todo, res, per):
    """The task's runs in the scores file (studies.benchmark.rl_report): every trained model's and every
    scripted policy's episodes on the test seeds, with their normalised scores."""
    zero, one = rl_report.scale(per)
    tid = task_id(task)
    base = per.get("best_constant")
    scores["tasks"][task] = {"env_id": tid, "no_therapy": zero, "reference": one,
                             "best_constant": float(np.mean([r["return"] for r in base])) if base else None}
    for r in todo:
        got = res.get(r.key, {})
        if r.config["task"] != task or not got.get("ok"):
            continue
        recs = got["result"]["records"]
        if "label" in r.config:
            meta = json.loads((Path(r.config["model"]) / "final.json").read_text())
            scores["runs"].append(rl_report.run_entry(r.config["label"], int(meta["seed"]), task, tid, recs, zero,
                                                      one, meta))
        else:
            scores["runs"].append(rl_report.run_entry(r.config["agent"], None, task, tid, recs, zero, one))


def _fmt(iv: Interval):
    return f"{iv.mean:.1f} [{iv.lo:.1f}, {iv.hi:.1f}]"


def rows_for(task, res, pooled=None):
    """The task's leaderboard rows (dicts), from {agent: records}; ``pooled``:
    {agent: every episode of its training seeds} for the algorithm rows, whose
    outcome counts are then over all of them (their returns are per-seed means)."""
    pooled = pooled or {}
    base = res.get("best_constant")
    zero = float(np.mean([r["return"] for r in res["no_therapy"]]))
    top = "oracle" if "oracle" in res else "reference"
    one = float(np.mean([r["return"] for r in res[top]]))
    rows = []
    for agent, rec in res.items():
        s = summary(rec, baseline=base if agent != "best_constant" else None, zero=zero, one=one)
        n = s["n"]
        oc = s["outcomes"]
        vs_ref = paired(rec, res["reference"]) if agent != "reference" else None
        row = {"task": task, "agent": agent, "n": n, "return": _fmt(s["mean"]), "mean": s["mean"].mean,
               "minus_reference": _fmt(vs_ref) if vs_ref else "-",
               "ref_lo": vs_ref.lo if vs_ref else math.nan, "ref_hi": vs_ref.hi if vs_ref else math.nan,
               "paired_mean": s["paired"].mean if "paired" in s else math.nan,
               "score": s["score"], "paired": _fmt(s["paired"]) if "paired" in s else "-",
               "paired_lo": s["paired"].lo if "paired" in s else math.nan,
               "paired_hi": s["paired"].hi if "paired" in s else math.nan,
               "extinct": oc.get("extinct", (0, (0.0, 0.0))), "failure": None, "steps": s["steps"], "dose": s["dose"],
               "one": top}
        if agent in pooled:
            n = len(pooled[agent])
            oc = {k: (v, wilson(v, n)) for k, v in outcomes(pooled[agent]).items()}
            row["extinct"] = oc.get("extinct", (0, wilson(0, n)))
        fail = sum(v for k, (v, _) in oc.items() if k in FAILED)
        row["failure"] = (fail, wilson(fail, n))
        row["outcomes"] = {k: v for k, (v, _) in oc.items()}
        rows.append(row)
    return rows


def algo_mean(records_by_seed):
    """An algorithm's records: per test seed, the mean return over its training seeds."""
    by_seed = {}
    for rec in records_by_seed:
        for r in rec:
            by_seed.setdefault(r["seed"], []).append(r)
    out = []
    for _, rs in sorted(by_seed.items()):
        r = dict(rs[0])
        for k in ("return", "steps", "dose"):   # exact where the seeds agree (seeds that all kept a base policy)
            r[k] = float(seed_mean([x[k] for x in rs]))
        out.append(r)
    return out


def headline(rows, tasks, chosen=None):
    """One row per task: the baselines and the protocol's agent (mean over its training seeds).

    :param rows: the leaderboard's rows.
    :param tasks: the task names.
    :param chosen: ``{task: label}`` of the protocol's agent chosen on validation patients
        (results/protocol_choice.json: the long runs of the chosen family or the residual agents); a task
        without an entry takes its long runs (``<algo>-long``), and a task without those the best
        stated-budget algorithm by its test mean, marked as chosen on test (not a result).
    :returns: the table's lines.
    """
    chosen = chosen or {}
    out = []
    for t in tasks:
        rs = {r["agent"]: r for r in rows if r["task"] == t}
        if not rs:
            continue
        algos = [r for a, r in rs.items() if "(mean of" in a]
        pick = [r for r in algos if r["agent"].split(" ")[0] == chosen.get(t)]
        long = pick or [r for r in algos if r["agent"].split(" ")[0].endswith(LONG_SUFFIX)]
        best = max(long or algos, key=lambda r: r["mean"]) if algos else None
        name = "-"
        if best:
            n = best["agent"].split("(mean of ")[1].split(" ")[0]
            name = f"{best['agent'].split(' ')[0]} ({n} seeds{'' if long else '; chosen on test'}) {best['return']}"
        out.append([task_id(t).split("/")[-1], rs["no_therapy"]["return"], rs["best_constant"]["return"],
                    rs["reference"]["return"], rs["oracle"]["return"] if "oracle" in rs else "-", name,
                    best["paired"] + (" **beats**" if best["paired_lo"] > 0 else "") if best else "-",
                    best["minus_reference"] + (" **beats**" if best.get("ref_lo", math.nan) > 0 else "")
                    if best else "-"])
    return report.table(["task", "no therapy", "best constant", "reference", "oracle",
                         "trained: the protocol's agent (mean of seeds)",
                         "trained - constant", "trained - reference"], out)


SEED_ROW = re.compile(r"_s\d+$")   # a single training seed's row (its model folder, ``<label>_s<seed>``)


def toxicity_table(per, order):
    """Where the task tracks toxicity: per agent (single seeds too), the episodes ended by the toxicity
    limit, the mean return of the others, and the peak toxicity (fraction of the limit) across episodes.  A
    failure is charged to the horizon (~-140 here), so a rare one decides the mean; this shows how rare, and
    how close to the limit a policy doses.  Empty where no episode had any toxicity."""
    if not any(r.get("toxicity_max", 0.0) > 0 for rec in per.values() for r in rec):
        return []
    body = []
    for agent in order:
        rec = per.get(agent)
        if not rec:
            continue
        rest = [r["return"] for r in rec if r["outcome"] != "toxicity"]
        peak = np.quantile([r["toxicity_max"] for r in rec], [0.5, 0.9, 0.99])
        body.append([agent, f"{len(rec) - len(rest)}/{len(rec)}", f"{np.mean(rest):.2f}" if rest else "-",
                     " / ".join(f"{q:.3f}" for q in peak)])
    return (["", "Toxicity (an algorithm's seeds pooled): episodes ended by the toxicity limit, the mean return "
             "of the other episodes, and the peak toxicity as a fraction of the limit (median / 90th / 99th "
             "percentile over episodes).", ""]
            + report.table(["agent", "toxicity failures", "return without them", "peak toxicity"], body))


def checkpoint_choice(model_dirs):
    """The long runs' checkpoint choice, from their final.json (validation patients only): the point the curve
    alone would choose (best mean on its 30 validation seeds) and the point chosen by scoring the curve's best
    points again on all the validation seeds (tissue_env.training.zoo.rescore), with each one's mean and
    failures there.  Runs chosen by the curve alone say so."""
    body = []
    for d in model_dirs:
        meta = json.loads((Path(d) / "final.json").read_text())
        sel = meta.get("selected", {})
        scored = sel.get("rescored")
        curve_best = max(meta["curve"], key=lambda c: c["mean"])
        if not scored:
            body.append([Path(d).name, f"{curve_best['steps'] // 1000}k ({curve_best['mean']:.2f})", "-", "-",
                         "the curve alone (before the second stage)"])
            continue

        def cell(e):
            bad = sum(n for o, n in e["outcomes"].items() if o in FAILED)
            return f"{e['steps'] // 1000}k: {e['mean']:.2f}, {bad} failed"

        first = next((e for e in scored if e["steps"] == curve_best["steps"]), None)
        pick = next(e for e in scored if e["steps"] == sel["steps"])
        n = sel["rescore_seeds"][1] - sel["rescore_seeds"][0] + 1
        body.append([Path(d).name, f"{curve_best['steps'] // 1000}k ({curve_best['mean']:.2f})",
                     cell(first) if first else "-", cell(pick),
                     f"{len(scored)} points on {n} validation seeds"
                     + (f" x {sel['rescore_replicates']} replicates" if sel.get("rescore_replicates", 1) > 1
                        else "")])
    if not body:
        return []
    return (["", "Checkpoint choice of the long runs (validation patients only; final.json's `selected`): the "
             "curve's best point (mean on its 30 seeds), that point scored on all the validation seeds, and "
             "the point chosen there (mean, episodes failed).", ""]
            + report.table(["run", "curve's best", "it, on all validation seeds", "chosen", "scored"], body))


def by_variant(per, order):
    """Where a task's patients carry a hidden variant (the biopsy task's mutant phenotype): per agent and
    variant, the patients, cures, mean return and mean dose (an algorithm's seeds pooled), so that a policy
    that treats one phenotype and misses the other shows it.  Empty for tasks with one variant."""
    variants = sorted({r["variant"] for rec in per.values() for r in rec if r.get("variant") is not None})
    if len(variants) < 2:   # the other tasks draw one mutant kind: nothing to split
        return []
    body = []
    for agent in order:
        if agent not in per or SEED_ROW.search(agent):
            continue
        cells = []
        for v in variants:
            rs = [r for r in per[agent] if r.get("variant") == v]
            cured = sum(r["outcome"] == "extinct" for r in rs)
            cells.append(f"{cured}/{len(rs)} cured, {np.mean([r['return'] for r in rs]):.1f}, dose "
                         f"{np.mean([r['dose'] for r in rs]):.1f}" if rs else "-")
        body.append([agent] + cells)
    return (["", "By the mutant's hidden phenotype (the variant the env drew; an algorithm's seeds pooled): "
             "episodes cured / episodes, mean return, mean dose.", ""]
            + report.table(["agent"] + [f"variant {v}" for v in variants], body))


def _verdict(lo, hi):
    return "beats" if lo > 0 else "is below" if hi < 0 else "is not told apart from"


def reading(rows, tasks):
    """Per task: who beats the best constant (paired interval above 0) and by
    what share of the headroom between the constant and the score's 1."""
    out = []
    for t in tasks:
        rs = {r["agent"]: r for r in rows if r["task"] == t}
        if not rs:
            continue
        const, top = rs["best_constant"], rs[rs["best_constant"]["one"]]
        head = top["mean"] - const["mean"]
        win = [r for r in rs.values() if r["paired_lo"] > 0]
        trained = [r for a, r in rs.items() if "(mean of" in a]
        parts = [f"**{task_id(t)}** (best constant {const['return']}, {const['one']} {top['return']}; "
                 f"headroom {head:.1f})"]
        if win:
            parts.append("beat the best constant: " + ", ".join(
                f"{r['agent']} by {r['paired']} ({100 * r['paired_mean'] / head:.0f} % of the headroom)"
                if head > 0 else f"{r['agent']} by {r['paired']}" for r in sorted(win, key=lambda r: -r["mean"])))
        else:
            parts.append("nothing beats the best constant with an interval above 0")
        for r in trained:
            verdict = _verdict(r["paired_lo"], r["paired_hi"])
            ref = _verdict(r["ref_lo"], r["ref_hi"])
            parts.append(f"{r['agent']} {verdict} the best constant and {ref} the reference ({r['minus_reference']})")
        out.append("- " + "; ".join(parts) + ".")
    return out


def budget_of(model_dirs):
    """The training budget of one algorithm's seeds: env steps (a range where its seeds stopped at different
    points, as long runs do when their curves go flat), fidelity, mean wall time and the seed count."""
    metas = [json.loads((Path(d) / "final.json").read_text()) for d in model_dirs]
    lo, hi = min(m["timesteps"] for m in metas) // 1000, max(m["timesteps"] for m in metas) // 1000
    steps = f"{lo}k" if lo == hi else f"{lo}k-{hi}k"
    wall = np.mean([m["wall_s"] for m in metas])
    what = "agent steps (2 per env step)" if metas[0]["algo"] == "SelfPlayPPO" else "env steps"
    return f"{steps} {what} ({metas[0]['train_fidelity']}), {wall / 60:.1f} min each, {len(metas)} seeds"


def plot_curves(zoo, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TASKS if t in zoo]
    if not tasks:
        return None
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, t in zip(axes[0], tasks):
        for algo, dirs in sorted(zoo[t].items()):
            metas = [json.loads((Path(d) / "final.json").read_text()) for d in dirs]
            curves = [m["curve"] for m in metas]
            per_env_step = 2 if metas[0].get("algo") == "SelfPlayPPO" else 1   # it counts agent steps: 2 per env step
            n = min(len(c) for c in curves)   # long runs stop when flat: the points every seed has
            steps = np.array([p["steps"] for p in curves[0][:n]]) / per_env_step
            vals = np.array([[p["mean"] for p in c[:n]] for c in curves])
            m = vals.mean(axis=0)
            split = curve_split(metas[0])
            line, = ax.plot(steps, m, marker="o", ls="-" if split == "valid" else "--",
                            label=f"{algo} ({len(vals)} seeds, {split} curve)")
            ax.fill_between(steps, vals.min(axis=0), vals.max(axis=0), color=line.get_color(), alpha=0.2)
        ax.set_title(task_id(t).split("/")[-1], fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("return on 30 curve seeds")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_board(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TASKS if any(r["task"] == t for r in rows)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.6), squeeze=False)
    for ax, t in zip(axes[0], tasks):
        rs = [r for r in rows if r["task"] == t and not SEED_ROW.search(r["agent"])]
        ax.barh([r["agent"] for r in rs], [max(-1.0, r["score"]) for r in rs], color="tab:blue")
        ax.axvline(0, color="k", lw=0.8)
        ax.axvline(1, color="k", lw=0.8, ls=":")
        ax.set_title(task_id(t).split("/")[-1], fontsize=9)
        ax.set_xlabel(f"normalised score (1 = {rs[0]['one']})", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def parse_args(argv=None):
    """The leaderboard's command line (``--help``); unknown tasks refused."""
    ap = cli.parser(__doc__, workers=True, sweep=True, runs="runs/leaderboard")
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--test", type=int, default=100, help="test seeds (the first N of TEST_SEEDS)")
    ap.add_argument("--models", default="models/zoo", help="trained models (python -m tissue_env.training.zoo)")
    ap.add_argument("--residual", default=DEFAULT_RESIDUAL,
                    help="residual agents (python -m studies.benchmark.residual); '' for none")
    ap.add_argument("--train", action="store_true", help="train the zoo first (resumable)")
    ap.add_argument("--scripted-only", action="store_true", help="baselines only, no trained agents")
    ap.add_argument("--discrimination", default="results", help="folder of discrimination.json (the best constants)")
    args = cli.parse(ap, SCRIPT, argv)
    args.tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in args.tasks if t not in TASKS]
    if bad:
        raise SystemExit(f"--tasks: {bad} unknown; allowed: {list(TASKS)}")
    return args


def task_records(task, todo, res, failed):
    """One task's records from a sweep of agents: per agent (scripted, or one training seed) its records, and
    per trained label its training seeds averaged seed by seed (:func:`algo_mean`) as
    ``"<label> (mean of N seeds)"``.

    :param task: the task's name.
    :param todo: the sweep's runs (config ``task``, ``agent``, optionally ``label``).
    :param res: the sweep's results per run key.
    :param failed: a list the failed or missing runs are appended to, ``(key, error)``.
    :returns: ``(per, pooled)``: records per agent (the means included), and per mean row every seed's
        episodes pooled.
    """
    per, by_label = {}, {}
    for r in todo:
        if r.config["task"] != task:
            continue
        got = res.get(r.key, {})
        if not got.get("ok"):
            failed.append((r.key, got.get("error", "missing")))
            continue
        per[r.config["agent"]] = got["result"]["records"]
        if "label" in r.config:
            by_label.setdefault(r.config["label"], []).append(got["result"]["records"])
    pooled = {}
    for label, recs in sorted(by_label.items()):
        name = f"{label} (mean of {len(recs)} seeds)"
        per[name] = algo_mean(recs)
        pooled[name] = [x for rec in recs for x in rec]
    return per, pooled


def collect(tasks, todo, res, scores):
    """The leaderboard's rows from the sweep's results: per task every agent's records, each algorithm's
    training seeds pooled and averaged seed by seed, the rliable scores added to ``scores``.

    :returns: ``(rows, raw, failed)``: the table rows, the records per task and agent, the failed runs.
    """
    rows, failed, raw = [], [], {}
    for t in tasks:
        per, pooled = task_records(t, todo, res, failed)
        if "no_therapy" in per and "best_constant" in per:
            rows += rows_for(t, per, pooled)
        raw[t] = {a: pooled.get(a, rec) for a, rec in per.items()}
        if "no_therapy" in per and "reference" in per:
            add_scores(scores, t, todo, res, per)
    return rows, raw, failed


def report_head(args, tasks, rows, wall, zoo_models):
    """The report's header, the headline and the fresh-test note."""
    lines = report.header(
        "Therapy benchmark: leaderboard", args.command,
        f"{args.test} test seeds per task (`tissue_env.evaluation.TEST_SEEDS[:{args.test}]`), reference fidelity, "
        "deterministic actions. Return: mean [95 % t interval]; score: 0 = no therapy, 1 = the oracle (or the "
        "reference where no oracle is defined); paired: agent - best constant dose, seed by seed, 95 % t "
        "interval; extinct / failed: count of episodes with a 95 % Wilson interval of the rate (failed = "
        "fixation, progression, toxicity, collapse or a numerical error). An algorithm's row averages its "
        "training seeds' returns seed by seed (its extinct / failed counts are over all its seeds' episodes); "
        "`*_sN` rows are the single training seeds. "
        f"Evaluation wall time of the runs done in this call: {wall / 60:.1f} min; each run's own in "
        "runs/leaderboard/. Training wall times come from the training runs (models/zoo/*/*/final.json), "
        "which shared the 2 cores with other runs: they state the budget, they are not benchmarks.")
    chosen = (_measured(args.discrimination, "protocol_choice.json") or {}).get("chosen", {})
    return lines + ["", "## Headline", "",
                    "The trained row is the protocol's agent: per task the family chosen on validation patients "
                    "(results/family_choice.md), trained until its validation curve is flat, its checkpoint chosen "
                    "on validation patients; then, on all 100 validation patients, those long runs or the residual "
                    "agents (a learned correction to the reference, below), whichever scores higher "
                    f"(results/protocol_choice.md). {TEST_NOTE} " + split_note(zoo_models), ""] \
        + headline(rows, tasks, chosen) + fresh_note(args.discrimination, tasks)


def report_aggregates(scores, out):
    """The rliable section (every task scored): IQM, optimality gap, probabilities of improvement."""
    aggs = {}
    if set(scores["tasks"]) == set(TASKS):
        aggs = rl_report.aggregates(scores, list(TASKS), plot=out / "performance_profile.png")
        scores["aggregates"] = aggs
    if not aggs:
        return []
    return ["", "## Across the four tasks (rliable)", "",
            "Normalised score per run and task: (mean return - no therapy) / (reference - no therapy) over "
            "the test seeds (0 = no therapy, 1 = the reference policy). For every algorithm with runs on all "
            "four tasks: interquartile mean and optimality gap of the runs x tasks scores with 95 % stratified "
            "bootstrap intervals over training seeds, and the probability of improvement over the reference "
            "and over the best constant (Agarwal et al. 2021, `rliable`; deterministic policies count as one "
            "run). Performance profiles: results/performance_profile.png; every run's episodes: "
            "results/scores.json (schema in studies/benchmark/rl_report.py).", ""] + rl_report.table(aggs)


def report_task(t, rows, raw, zoo_models):
    """One task's section: budgets, the table of agents, by variant, toxicity and the checkpoint choice."""
    rs = [r for r in rows if r["task"] == t]
    if not rs:
        return []
    lines = ["", f"## {task_id(t)}", ""]
    if t in zoo_models:
        lines += ["Training budgets: " + "; ".join(f"{a}: {budget_of(d)}" for a, d in
                                                   sorted(zoo_models[t].items())), ""]
    lines += report.table(
        ["agent", "return", "score", "minus best constant (paired)", "minus reference (paired)", "extinct",
         "failed", "steps", "dose"],
        [[r["agent"], r["return"], f"{r['score']:.2f}",
          r["paired"] + (" **beats**" if r["paired_lo"] > 0 else ""),
          r["minus_reference"] + (" **beats**" if r["ref_lo"] > 0 else ""),
          f"{r['extinct'][0]} [{100 * r['extinct'][1][0]:.0f}-{100 * r['extinct'][1][1]:.0f} %]",
          f"{r['failure'][0]} [{100 * r['failure'][1][0]:.0f}-{100 * r['failure'][1][1]:.0f} %]",
          f"{r['steps']:.0f}", f"{r['dose']:.1f}"] for r in sorted(rs, key=lambda r: -r["mean"])])
    order = [r["agent"] for r in sorted(rs, key=lambda r: -r["mean"])]
    lines += by_variant(raw.get(t, {}), order) + toxicity_table(raw.get(t, {}), order)
    return lines + checkpoint_choice([d for a, ds in sorted(zoo_models.get(t, {}).items())
                                      if a.endswith(LONG_SUFFIX) for d in ds])


def _measured(out, name):
    """A study's records in the results folder, or None where that study has not run.

    :param out: the results folder.
    :param name: the file's name.
    :returns: the parsed JSON or None.
    """
    path = Path(out) / name
    return json.loads(path.read_text()) if path.exists() else None


def report_headroom(out):
    """The headroom section: per task, the reference and the protocol's agent against the planner's ceiling
    (``<out>/headroom.json``, written by ``python -m studies.benchmark.headroom`` from the ceiling study's test
    patients); none while that file is absent.

    :param out: the results folder.
    :returns: the section's lines.
    """
    got = _measured(out, "headroom.json")
    if got is None:
        return []

    def iv(x):
        return f"{x[0]:+.2f} [{x[1]:.2f}, {x[2]:.2f}]"

    rows = [[t, h["n"], h.get("agent_family", "-"), iv(h["ceiling_minus_reference"]), iv(h["ceiling_minus_agent"]),
             f"{h['score_ceiling_reference']:.3f}", f"{h['score_ceiling_agent']:.3f}",
             "-" if h["gap_closed"] != h["gap_closed"] else f"{h['gap_closed']:.2f}"]
            for t, h in got["tasks"].items()]
    return (["", "## Headroom: against the planner's ceiling", "",
             f"From [headroom.md](headroom.md) (`{got['command']}`): the planner's ceiling on the first test "
             f"patients (`{got['ceiling']}`), paired patient by patient with the reference and the protocol's "
             f"agent (results/protocol_choice.md, mean over its seeds); scores with the ceiling as the top "
             f"(0 = no therapy, 1 = ceiling); gap closed = (agent - reference) / (ceiling - reference) where the "
             f"ceiling is above the reference.", ""]
            + report.table(["task", "n", "agent", "ceiling - reference", "ceiling - agent", "reference / ceiling",
                            "agent / ceiling", "gap closed"], rows) + _observed_lines(got, iv))


def _observed_lines(got, iv):
    """The headroom section's observation-only ceiling rows (agents.BeliefPlanner), where it was measured."""
    seen = {t: h["observed"] for t, h in got["tasks"].items() if h.get("observed")}
    if not seen:
        return []
    rows = [[t, o["n"], iv(o["observed_minus_reference"]), iv(o["full_minus_observed"]), iv(o["observed_minus_agent"]),
             f"{o['score_observed_agent']:.3f}",
             "-" if o["gap_closed_observed"] != o["gap_closed_observed"] else f"{o['gap_closed_observed']:.2f}"]
            for t, o in seen.items()]
    return (["", "The observation-only planner (`agents.BeliefPlanner`: the planner on a belief built from the "
                 "observations alone, what a planner reaches from the agent's information), same patients:", ""]
            + report.table(["task", "n", "observed - reference", "full - observed", "observed - agent",
                            "agent / observed", "gap closed"], rows))


def report_residual(out):
    """The residual agents' section: PPO correcting the reference's doses, on the test patients beside the
    reference, the best constant, the protocol's agent and the ceiling (``<out>/residual.json``, written by
    ``python -m studies.benchmark.residual --test N``); none while that file or its test card is absent.

    :param out: the results folder.
    :returns: the section's lines.
    """
    got = _measured(out, "residual.json")
    if got is None or "table" not in got:
        return []
    lines = ["", "## Residual agents: learning a correction to the reference", "",
             f"From [residual.md](residual.md) (`{got['command']}`): PPO-norm learns a correction to the reference "
             f"policy's doses (agents.residual), trained on training patients, its checkpoint chosen on validation "
             f"patients among points that include the untrained correction (the reference itself); the row is the "
             f"mean over its training seeds, patient by patient; differences paired patient by patient.", ""]
    lines += report.table(got["table"]["head"], got["table"]["rows"])
    if got.get("ceiling_table"):
        lines += ["", "On the planner's ceiling's patients (gap closed = (residual - reference) / (ceiling - "
                      "reference) where the ceiling is above the reference):", ""]
        lines += report.table(got["ceiling_table"]["head"], got["ceiling_table"]["rows"])
    return lines


def report_replicates(out):
    """The noise-replicates section: per task, the protocol's agent against the reference on the leaderboard's
    single episode per patient and on several replicates of the same test patients (``<out>/replicates_test*.json``,
    written by ``python -m studies.benchmark.replicates --split test``); none while no such file is present.

    :param out: the results folder.
    :returns: the section's lines.
    """
    rows, commands = [], []
    for path in sorted(Path(out).glob("replicates_test*.json")):
        got = json.loads(path.read_text())
        commands.append(f"[{path.stem}.md]({path.stem}.md) (`{got['command']}`)")
        for t, v in got["tasks"].items():
            sm = v.get("summary")
            if sm:
                who = sm["agent"] + (f" ({v['models']})" if v.get("models", DEFAULT_RESIDUAL) != DEFAULT_RESIDUAL
                                     else "")
                rows.append([t, sm["n"], who, _fmt_list(sm["minus_reference_one"]), sm["replicates"],
                             _fmt_list(sm["minus_reference"]), _fmt_list(sm["minus_best_constant"]),
                             f"{sm['within_sd_reference']:.2f}", f"{sm['between_sd_reference']:.2f}"])
    if not rows:
        return []
    return (["", "## Noise replicates: the agent against the reference with the luck averaged out", "",
             "From " + ", ".join(commands) + ": every test patient run several times per policy (the same patient "
             "and starting tissue, other births, deaths and mutations; replicate 0 is the episode above), paired "
             "patient by patient on each patient's mean; within / between: the reference's spread of one episode "
             "around its patient's mean, and of the patients' own means.", ""]
            + report.table(["task", "n", "agent", "agent - reference, 1 episode", "replicates",
                            "agent - reference", "agent - best constant", "within sd", "between sd"], rows))


def _fmt_list(x):
    return f"{x[0]:+.2f} [{x[1]:.2f}, {x[2]:.2f}]"


def report_transfer(out):
    """The transfer section: every task at 100, 400 and 1,600 cells on the test patients, scored by the policies
    set at 100 cells (``<out>/sizes.json``, written by ``python -m studies.tasks.sizes --split test``); none while
    that file is absent.

    :param out: the results folder.
    :returns: the section's lines.
    """
    got = _measured(out, "sizes.json")
    if got is None:
        return []

    size_set = size_cards(out)
    size_ref = size_cards(out, "chosen")

    def rate(recs):
        n = len(recs)
        ext = sum(r["outcome"] == "extinct" for r in recs)
        bad = sum(r["outcome"] in FAILED for r in recs)
        return f"{ext}/{n} / {bad}/{n}"

    rows = []
    for key, recs in got["records"].items():
        task, n0 = key.rsplit("-n", 1)
        ref, const = recs["reference"], recs["best_constant"]
        row = [task, n0, len(ref), str(t_interval(returns(const))), str(t_interval(returns(ref))),
               str(paired(ref, const)), rate(const), rate(ref)]
        per = recs.get("trained")
        if per:
            mean = algo_mean(per)
            row += [f"{t_interval(returns(mean))} ({len(per)} seeds)", str(paired(mean, const)),
                    str(paired(mean, ref)), rate([r for rs in per for r in rs])]
        else:
            row += ["-"] * 4
        seeds = {r["seed"] for r in ref}       # a size's card covers more test patients: the table's alone
        own = [r for r in size_set.get((task, int(n0)), []) if r["seed"] in seeds]
        if own:
            row += [str(t_interval(returns(own))), str(paired(ref, own)), str(paired(mean, own)) if per else "-"]
        else:
            row += ["-"] * 3
        res = recs.get("residual")
        rmean = algo_mean(res) if res else None
        if res:
            row += [f"{t_interval(returns(rmean))} ({len(res)} seeds)", str(paired(rmean, const)),
                    str(paired(rmean, ref)), rate([r for rs in res for r in rs])]
        else:
            row += ["-"] * 4
        sref = [r for r in size_ref.get((task, int(n0)), []) if r["seed"] in seeds]
        if sref:
            row += [str(t_interval(returns(sref))), str(paired(sref, own)) if own else "-", rate(sref),
                    str(paired(mean, sref)) if per else "-", str(paired(rmean, sref)) if res else "-"]
        else:
            row += ["-"] * 5
        rows.append(row)
    return (["", "## Transfer across lesion sizes", "",
             f"From [sizes.md](sizes.md) (`{got['command']}`): the first {len(got['seeds'])} test patients, the same "
             f"patient seeds at every size, reference fidelity. Every policy is the one set at 100 cells: the best "
             f"constant dose chosen at 100 cells on validation patients, the reference policy (built for each size's "
             f"configuration), and the long runs of the family chosen on validation, trained at 100 cells (mean over "
             f"their training seeds, seed by seed; rates over all their episodes), and the residual agents (the "
             f"protocol's agent, trained at 100 cells, the reference inside them built for the size). "
             f"Differences paired patient by patient; rates: extinct / "
             f"failed episodes. 'Size constant' and 'size reference': the best constant and the reference's "
             f"options set at that size on training and validation patients (`python -m studies.tasks."
             f"size_reference --constants --test`, size_reference_n*.json), on the same test patients.", ""]
            + report.table(["task", "n0", "n", "best constant", "reference", "reference - best constant",
                            "best constant: extinct / failed", "reference: extinct / failed", "trained",
                            "trained - best constant", "trained - reference", "trained: extinct / failed",
                            "size constant", "reference - size constant", "trained - size constant", "residual",
                            "residual - best constant", "residual - reference", "residual: extinct / failed",
                            "size reference", "size reference - size constant", "size reference: extinct / failed",
                            "trained - size reference", "residual - size reference"], rows))


def size_cards(out, policy="size_constant"):
    """The test records of a policy set per size (``<out>/size_reference*.json`` with a test card).

    :param out: the results folder.
    :param policy: ``"size_constant"`` (the best constant set for the size) or ``"chosen"`` (the reference's
        options set for it).
    :returns: ``{(task, n0): records}``.
    """
    found = {}
    for path in sorted(Path(out).glob("size_reference*.json")):
        for key, entry in json.loads(path.read_text()).get("tasks", {}).items():
            recs = entry.get("test", {}).get(policy)
            if recs:
                task, n0 = key.rsplit("-n", 1)
                found[(task, int(n0))] = recs
    return found


def main(argv=None):
    from tissue_env.sweep import backend_kwargs, run_sweep

    args = parse_args(argv)
    tasks = args.tasks
    if args.train:
        from tissue_env.training import zoo

        zoo.main(["--tasks", ",".join(tasks), "--workers", str(args.workers), "--out", args.models])
    out = Path(args.out)
    todo = runs(tasks, args.test, args.discrimination, args.models, args.scripted_only, args.residual or None)
    c0 = time.time()
    res = run_sweep(todo, evaluate_one, Path(args.runs), workers=args.workers, desc="leaderboard",
                    match=("model_sha",), **backend_kwargs(args))
    wall = time.time() - c0
    zoo_models = {} if args.scripted_only else models(args.models)
    scores = {"schema": rl_report.SCHEMA, "command": args.command, "tasks": {}, "runs": []}
    rows, raw, failed = collect(tasks, todo, res, scores)
    lines = report_head(args, tasks, rows, wall, zoo_models) + report_aggregates(scores, out)
    for t in tasks:
        lines += report_task(t, rows, raw, zoo_models)
    lines += report_headroom(out) + report_residual(out) + report_replicates(out) + report_transfer(out)
    lines += ["", "## Reading (generated from the rows above)", ""] + reading(rows, tasks)
    if failed:
        lines += ["", "Runs that failed: " + "; ".join(f"{k}: {e.splitlines()[-1]}" for k, e in failed)]
    report.write(out / "leaderboard.md", lines, echo=False)
    (out / "leaderboard.json").write_text(json.dumps(rows, indent=1, default=float))
    rl_report.write(scores, out / "scores.json")
    plot_board(rows, out / "leaderboard.png")
    if zoo_models:
        plot_curves(zoo_models, out / "learning_curves.png")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
