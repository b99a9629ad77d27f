"""Noise replicates: how much of a task's score is the patient and how much
the luck of its noise, and the protocol's agent against the reference with
that luck averaged out.

    python -m studies.benchmark.replicates [--tasks resistance] [--split valid] [--n 100] [--replicates 10]
        [--tag TEXT] [--workers 2] [--models models/zoo] [--residual models/residual]

The benchmark scores each policy with one episode per patient (its seed's).
A seed fixes the patient and its starting tissue, and also its births,
deaths and mutations, which on some tasks decide the outcome more than the
therapy does.  Here every patient of the first ``--n`` of the split is run
``--replicates`` times per policy (:func:`tissue_env.evaluation.run_episode`
``replicate=r``: the same patient and starting tissue, the noise drawn from
streams of ``r``, the same ``r`` for every policy; replicate 0 is the
benchmark's own episode), for the reference policy, the best constant
(``tissue_env.envs.catalog.best_constant``) and every training seed of the
protocol's agent (results/protocol_choice.json's choice, its models under
``--residual`` or ``--models``).  Nothing is chosen here.

Reported per task (``<out>/replicates_<split>.md`` and ``.json``, ``_<tag>`` before the suffix with
``--tag``):

- per policy: the mean of replicate 0 (the benchmark's figure) and of all
  replicates (mean [95 % t interval] over patients of each patient's mean),
  the standard deviation of one episode around its patient's mean (within)
  and of the patients' true means (between: the variance of the means less
  the within part's share, floored at 0);
- the agent (its seeds averaged patient by patient) minus the reference and
  minus the best constant, paired patient by patient on the means of the
  first 1, 2, 4, ... replicates: how the interval narrows with replicates;
- replicate 0 minus the others per policy, paired: on validation patients
  the protocol's agent was chosen on replicate 0, so a choice that rode the
  noise shows here as a replicate-0 lead the other replicates do not share.

Each (task, policy, patient) is one run of ``tissue_env.sweep`` (a file in
``--runs``, keyed by the replicate count and, for a model, checked against
its fingerprint), so the study resumes.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env._files import write_json
from tissue_env.envs import env_id
from tissue_env.envs.catalog import THERAPY_TASKS
from tissue_env.evaluation import SPLITS, seed_mean, t_interval

SCRIPT = "-m studies.benchmark.replicates"
BASELINES = ("reference", "best_constant")
_AGENTS = {}   # per worker process: the loaded agent of a (task, policy, model fingerprint)


def _agent(config):
    """The run's env and agent, loaded once per worker process.

    :param config: the run's config (its task and agent; a model's folder and fingerprint).
    :returns: ``(env, agent)``.
    """
    from studies.benchmark.leaderboard import load_trained, scripted_agent
    from tissue_env.evaluation import _agent as build
    from tissue_env.evaluation import _make_env

    key = (config["task"], config["agent"], config.get("model_sha"))
    if key not in _AGENTS:
        tid = env_id(config["task"])
        env = _make_env(tid, None)
        if "model" in config:
            agent = load_trained(config, tid)
        else:
            agent = build(scripted_agent(config["task"], config["agent"])[0], env.config)
        _AGENTS.clear()   # one at a time: a worker runs one policy's patients after another
        _AGENTS[key] = (env, agent)
    return _AGENTS[key]


def episodes(config, seed):
    """One sweep run: a policy on one patient, its replicates 0..R-1.

    :param config: the run's config (task, agent, ``replicates``).
    :param seed: the patient.
    :returns: ``{"records": one record per replicate, "seconds": wall time}``.
    """
    import torch

    from tissue_env.evaluation import run_episode

    torch.set_num_threads(1)
    env, agent = _agent(config)
    c0 = time.perf_counter()
    recs = [run_episode(env, agent, seed, replicate=r) for r in range(int(config["replicates"]))]
    return {"records": recs, "seconds": time.perf_counter() - c0}


def protocol_agent(task, choice, residual_root, model_root):
    """(label, model folders, residual?) of the task's protocol agent (results/protocol_choice.json).

    :param task: the task name.
    :param choice: the parsed protocol_choice.json.
    :param residual_root: the residual agents' models.
    :param model_root: the zoo's models.
    :returns: the label, its training seeds' folders (sorted), whether they are residual agents, and the folder
        they were read from.
    :raises SystemExit: when the choice names no agent for the task, or its models are missing.
    """
    from studies.benchmark.leaderboard import models

    label = (choice.get("chosen") or {}).get(task)
    if not label:
        raise SystemExit(f"protocol_choice.json: no agent chosen for {task!r}; run studies.benchmark.choose_protocol")
    residual = label.endswith("-residual")
    root = residual_root if residual else model_root
    dirs = models(root).get(task, {}).get(label, [])
    if not dirs:
        raise SystemExit(f"{label} ({task}): no models under {root}")
    return label, sorted(dirs), residual, str(root)


def runs(args, seeds):
    """The sweep's runs: per task the baselines and the protocol agent's seeds, one run per patient.

    :param args: the parsed arguments.
    :param seeds: the patients.
    :returns: ``(runs, {task: (agent label, its seeds' names, its models' folder)})``.
    """
    from studies.benchmark.leaderboard import model_config
    from tissue_env.sweep import Run

    choice = json.loads(Path(args.protocol_choice).read_text())
    out, agents = [], {}
    for task in args.tasks:
        label, dirs, residual, root = protocol_agent(task, choice, args.residual, args.models)
        agents[task] = (label, [Path(d).name for d in dirs], root)
        base = {"task": task, "split": args.split, "replicates": args.replicates}
        pols = [(a, {**base, "agent": a}) for a in BASELINES]
        pols += [(Path(d).name, {**base, **model_config(task, label, d, residual)}) for d in dirs]
        for name, cfg in pols:
            out += [Run(f"{task}-{args.split}-{name}-r{args.replicates}-s{s}", cfg, s) for s in seeds]
    return out, agents


def gather(res, todo, task, name):
    """(patients, R) returns of one policy, in the runs' patient order.

    :param res: the sweep's results by key.
    :param todo: the runs.
    :param task: the task name.
    :param name: the policy (a baseline's name, or a model folder's).
    :returns: the returns array.
    :raises RuntimeError: naming the run that failed or is missing.
    """
    rows = []
    for r in todo:
        if r.config["task"] == task and r.config["agent"] == name:
            got = res.get(r.key)
            if got is None or not got["ok"]:
                raise RuntimeError(f"run {r.key} failed: {None if got is None else got.get('error')}; rerun the "
                                   f"study to retry it")
            rows.append([rec["return"] for rec in got["result"]["records"]])
    return np.asarray(rows, dtype=float)


def outcome_counts(res, todo, task, names):
    """How the episodes of the policies ``names`` (one, or an agent's training seeds) ended, over every patient
    and replicate: ``{outcome: episodes}``, most frequent first.

    :param res: the sweep's results by key.
    :param todo: the runs.
    :param task: the task name.
    :param names: the policies' names (a baseline's, or model folders').
    :returns: the counts.
    """
    from collections import Counter

    c = Counter(rec["outcome"] for r in todo if r.config["task"] == task and r.config["agent"] in names
                for rec in res[r.key]["result"]["records"])
    return dict(c.most_common())


def components(x):
    """(within, between) standard deviations of returns ``x`` (patients, R): one episode around its patient's
    mean, and the patients' true means (floored at 0).

    :param x: returns, one row per patient, one column per replicate (R >= 2).
    :returns: the two standard deviations.
    """
    n, r = x.shape
    within = float(np.mean(np.var(x, axis=1, ddof=1)))
    between = float(np.var(x.mean(axis=1), ddof=1)) - within / r
    return within ** 0.5, max(between, 0.0) ** 0.5


def _iv(iv):
    return [float(iv.mean), float(iv.lo), float(iv.hi)]


def counts(r_max):
    """The replicate counts the narrowing table shows: 1, 2, 4, ... up to ``r_max`` (and ``r_max`` itself).

    :param r_max: the replicates run (>= 1).
    :returns: the increasing counts.
    """
    out, k = [], 1
    while k < r_max:
        out.append(k)
        k *= 2
    return out + [r_max]


def task_tables(task, res, todo, label, seeds_of_agent):
    """The task's rows: per policy, the differences by replicate count, and replicate 0 against the rest.

    :param task: the task name.
    :param res: the sweep's results by key.
    :param todo: the runs.
    :param label: the protocol agent's label.
    :param seeds_of_agent: its training seeds' folder names.
    :returns: ``(policy rows, difference rows, replicate-0 rows, {"returns": {policy: returns per patient},
        "summary": the agent against the baselines at one and at every replicate, "outcomes": {policy: how its
        episodes ended}})``.
    """
    pols = {a: gather(res, todo, task, a) for a in BASELINES}
    per_seed = [gather(res, todo, task, s) for s in seeds_of_agent]
    agent = seed_mean(per_seed, axis=0)   # exact where the seeds agree
    r_max = agent.shape[1]
    per = [(f"{label} ({len(per_seed)} seeds)", agent, per_seed)] + [(a, x, [x]) for a, x in pols.items()]
    runs_of = dict(zip([n for n, _, _ in per], [list(seeds_of_agent)] + [[a] for a in pols]))
    policy_rows, luck_rows, js, spread, ended = [], [], {}, {}, {}
    for name, x, parts in per:   # r_max >= 2 (parse_args)
        w, b = spread[name] = components(np.concatenate(parts, axis=0))
        ended[name] = outcome_counts(res, todo, task, runs_of[name])
        policy_rows.append([task, name, x.shape[0], str(t_interval(x[:, 0])), str(t_interval(x.mean(axis=1))),
                            f"{w:.1f}", f"{b:.1f}", ", ".join(f"{o} {n:,}" for o, n in ended[name].items())])
        luck_rows.append([task, name, str(t_interval(x[:, 0] - x[:, 1:].mean(axis=1)))])
        js[name] = [list(map(float, row)) for row in x]
    diff_rows, by_k = [], {}
    for k in counts(r_max):   # paired patient by patient: the rows share the runs' patient order
        m = {n: x[:, :k].mean(axis=1) for n, x, _ in per}
        a = m[per[0][0]]
        by_k[k] = (t_interval(a - m["reference"]), t_interval(a - m["best_constant"]))
        diff_rows.append([task, k, str(by_k[k][0]), str(by_k[k][1])])
    w, b = spread["reference"]
    summary = {"n": int(agent.shape[0]), "replicates": r_max, "agent": label,
               "minus_reference_one": _iv(by_k[1][0]), "minus_reference": _iv(by_k[r_max][0]),
               "minus_best_constant": _iv(by_k[r_max][1]), "within_sd_reference": w, "between_sd_reference": b}
    return policy_rows, diff_rows, luck_rows, {"returns": js, "summary": summary, "outcomes": ended}


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, runs="runs/replicates")
    ap.add_argument("--tasks", default="resistance", help="comma-separated task names (default: resistance)")
    ap.add_argument("--split", choices=("valid", "test"), default="valid",
                    help="patients: valid to size the study, test to report")
    ap.add_argument("--n", type=int, default=100, help="patients: the first N of the split's seeds")
    ap.add_argument("--replicates", type=int, default=10, help="noise replicates per patient and policy (>= 2)")
    ap.add_argument("--protocol-choice", default="results/protocol_choice.json",
                    help="the protocol's agent per task (python -m studies.benchmark.choose_protocol)")
    ap.add_argument("--tag", default="", help="appended to the report's name (_<tag>), so that a study of other "
                    "tasks or counts does not overwrite the report of the same split")
    ap.add_argument("--models", default="models/zoo", help="the zoo's models (the long runs)")
    ap.add_argument("--residual", default="models/residual", help="the residual agents' models")
    args = cli.parse(ap, SCRIPT, argv)
    args.tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in args.tasks if t not in THERAPY_TASKS]
    if bad or not args.tasks:
        ap.error(f"--tasks: {bad or args.tasks} unknown; allowed: {list(THERAPY_TASKS)}")
    if not 1 <= args.n <= len(SPLITS[args.split]):
        ap.error(f"--n = {args.n} is invalid; allowed: 1..{len(SPLITS[args.split])} ({args.split} patients)")
    if args.n < 2:
        ap.error(f"--n = {args.n} is invalid; allowed: 2..{len(SPLITS[args.split])} (a paired interval needs 2)")
    if args.replicates < 2:
        ap.error(f"--replicates = {args.replicates} is invalid; allowed: an integer >= 2")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    if args.tag and not all(c.isalnum() or c in "-." for c in args.tag):
        ap.error(f"--tag = {args.tag!r} is invalid; allowed: letters, digits, '-' and '.'")
    if not Path(args.protocol_choice).is_file():
        ap.error(f"--protocol-choice: {args.protocol_choice} not found; run studies.benchmark.choose_protocol")
    return args


def main(argv=None):
    from tissue_env.sweep import run_sweep

    args = parse_args(argv)
    seeds = list(SPLITS[args.split][: args.n])
    todo, agents = runs(args, seeds)
    c0 = time.time()
    res = run_sweep(todo, episodes, Path(args.runs), workers=args.workers, desc="replicate runs",
                    match=("model_sha",))
    wall = time.time() - c0
    pol, diff, luck, js = [], [], [], {}
    for task in args.tasks:
        label, names, root = agents[task]
        p, d, lk, j = task_tables(task, res, todo, label, names)
        pol, diff, luck = pol + p, diff + d, luck + lk
        js[task] = {"agent": label, "agent_seeds": names, "models": root, "patients": seeds, **j}
    secs = [x["result"]["seconds"] for x in res.values() if x.get("ok")]
    per_ep = np.sum(secs) / max(1, len(secs) * args.replicates)
    lines = report.header(
        "Noise replicates: the patient, its luck, and the protocol's agent against the reference", args.command,
        f"Patients: the first {args.n} {args.split} patients, each run {args.replicates} times per policy "
        "(tissue_env.evaluation.run_episode's replicate r: the same patient and starting tissue, births, deaths, "
        "mutations, polarity noise and clinic draws from streams of r, shared by the policies; replicate 0 is "
        "the benchmark's own episode), reference fidelity, deterministic actions. The agent: the protocol's "
        f"(results/protocol_choice.json), its training seeds averaged patient by patient. "
        f"{per_ep:.2f} s per episode (one core); {wall / 60:.1f} min of runs in this call. Returns: mean [95 % t "
        "interval] over patients; differences paired patient by patient.")
    lines += ["", "## Per policy", "",
              "Within: the standard deviation of one episode around its patient's mean; between: that of the "
              "patients' own means (what the patient decides)."]
    lines += report.table(["task", "policy", "patients", "replicate 0 (the benchmark's)", "all replicates",
                           "within sd", "between sd", "episodes ended (every seed and replicate)"], pol)
    lines += ["", "## The agent against the baselines, by replicates per patient", "",
              "Each patient's mean over its first k replicates (k = 1: the benchmark's comparison)."]
    lines += report.table(["task", "replicates", "agent - reference", "agent - best constant"], diff)
    lines += ["", "## Replicate 0 against the rest", "",
              "Replicate 0 minus the mean of the others, paired. On validation patients the agent's checkpoints and "
              "the protocol's family were chosen on replicate 0: a lead here that the baselines do not share is "
              "the choice's luck, not the policy's."]
    lines += report.table(["task", "policy", "replicate 0 - the rest"], luck)
    name = f"replicates_{args.split}" + (f"_{args.tag}" if args.tag else "")
    report.write(Path(args.out) / f"{name}.md", lines, echo=True)
    write_json(Path(args.out) / f"{name}.json", {"command": args.command, "replicates": args.replicates,
                                                  "tasks": js}, indent=1)
    return js


if __name__ == "__main__":
    main()
