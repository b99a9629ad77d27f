"""How good can a therapy be?  The simulator-based planner (``agents.Planner``:
model-predictive control on copies of the patient's full simulator state)
on a task's patients, at doubling planning budgets, beside the task's
reference policy (``agents.reference_policy``) and its best constant dose
(``tissue_env.envs.catalog.best_constant``: chosen on train and validation patients) on
the same patients.

    python -m studies.benchmark.ceiling [--tasks resistance,toxicity,collateral,hidden] [--split valid]
        [--n 20] [--scales 1,2,4] [--horizon 3] [--hold 5] [--candidates 8] [--futures 2] [--iterations 1]
        [--method cem] [--fidelity fast] [--tail 0] [--tail-policy hold|reference] [--switch-z 0]
        [--particles 0] [--tag TEXT] [--workers 1]

Patients: the first ``--n`` of the split's seeds (``valid`` while choosing the
budget and the planner's settings; ``test`` once, for the final figure).
Budget: scale ``s`` runs the planner with ``s x --candidates`` candidates
(so each scale doubles the simulated control steps per episode step:
horizon x candidates x futures x iterations).  The episodes run at the
reference fidelity, the planner's copies at ``--fidelity``.  Each (task,
policy or budget, seed) is one run of ``tissue_env.sweep`` (one file in
``runs/ceiling/`` (``--runs``), its key naming every planner setting): an
interrupted study resumes, and a changed setting is a new run.  Writes
``<out>/ceiling.md`` (split ``test``) or ``<out>/ceiling_valid.md`` (with
``_z<z>`` before the suffix when ``--switch-z`` is set, then ``_obs<K>`` for the
observation-only planner, ``--particles K``: ``agents.BeliefPlanner``, then ``_<tag>`` with
``--tag``), and the records beside
it (``.json``): per task and budget the planner's mean return
[95 % t interval], planner - reference and planner - best constant (paired,
seed by seed), the change from the previous budget (paired; converged when
it is smaller than the half-width of the planner's interval, as issue 35
asks), outcomes and the wall time per planned episode.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.envs import env_id
from tissue_env.envs.catalog import THERAPY_TASKS
from tissue_env.envs.config import FIDELITY
from tissue_env.evaluation import SPLITS, outcomes, paired, returns, t_interval
from tissue_env.sweep import Run, backend_kwargs, run_sweep

SCRIPT = "-m studies.benchmark.ceiling"
TASKS = THERAPY_TASKS
BASELINES = ("reference", "best_constant")
PLANNER_KEYS = ("horizon", "hold", "candidates", "futures", "iterations", "method", "fidelity", "seed")


def planner_settings(args, scale):
    """The planner's keyword arguments at budget ``scale`` (``scale x --candidates`` candidates)."""
    kw = {"horizon": args.horizon, "hold": args.hold, "candidates": args.candidates * scale,
          "futures": args.futures, "iterations": args.iterations, "method": args.method,
          "fidelity": args.fidelity, "seed": args.planner_seed, "tail": args.tail, "tail_policy": args.tail_policy}
    if args.switch_z:   # absent at 0: the runs from before the option keep their keys and configs
        kw["switch_z"] = args.switch_z
    if args.particles:  # the observation-only planner (absent: the full-information one, as before)
        kw["particles"] = args.particles
    return kw


def label(kw):
    """A planner setting as a run-key fragment (every setting named)."""
    # no tail: the keys of before; "+base": agents.Planner weighs the tail policy itself as a candidate (the
    # runs with a tail but without "+base" in runs/ceiling/ are of the planner before it did)
    tail = f"-t{kw['tail']}{kw['tail_policy']}" if kw.get("tail") else ""
    if kw.get("tail") and kw.get("tail_policy") == "reference":
        tail += "+base"
    if kw.get("switch_z"):
        tail += f"-z{kw['switch_z']:g}"
    if kw.get("particles"):
        tail += f"-obs{kw['particles']}"
    return (f"h{kw['horizon']}x{kw['hold']}-c{kw['candidates']}-f{kw['futures']}-i{kw['iterations']}-{kw['method']}-"
            f"{kw['fidelity']}-p{kw['seed']}{tail}")


def episode(config, seed):
    """One sweep run: one patient's episode under the planner or a baseline -> its record (with ``seconds``)."""
    task = config["task"]
    tid = env_id(task)
    c0 = time.perf_counter()
    if config["agent"] == "planner":
        from agents import BeliefPlanner, Planner, reference_policy
        from tissue_env.envs.therapy_env import make_registered

        kw = dict(config["planner"])
        env = make_registered(tid)
        kw["tail_policy"] = reference_policy(tid, env.config) if kw.get("tail_policy") == "reference" else None
        planner = BeliefPlanner(**kw) if kw.get("particles") else Planner(**kw)
        rec = planner.episode(env, seed)
    else:
        from agents import ConstantDose, reference_policy
        from tissue_env.evaluation import evaluate

        if config["agent"] == "reference":
            fac = lambda cfg: reference_policy(tid, cfg)   # noqa: E731
        else:
            d = list(config["doses"])
            fac = lambda cfg: ConstantDose(cfg, d)   # noqa: E731
        rec, = evaluate(fac, tid, [seed])
    rec["seconds"] = time.perf_counter() - c0
    return rec


def runs(args, seeds):
    from tissue_env.envs.catalog import best_constant

    out = []
    for task in args.tasks:
        base = {"task": task, "split": args.split}
        out += [Run(f"{task}-{args.split}-reference-s{s}", {**base, "agent": "reference"}, s) for s in seeds]
        d = [round(float(x), 6) for x in best_constant(task)]
        tag = "_".join(f"{x:g}" for x in d)
        out += [Run(f"{task}-{args.split}-constant{tag}-s{s}", {**base, "agent": "best_constant", "doses": d}, s)
                for s in seeds]
        for sc in args.scales:
            kw = planner_settings(args, sc)
            out += [Run(f"{task}-{args.split}-planner-{label(kw)}-s{s}",
                        {**base, "agent": "planner", "scale": sc, "planner": kw}, s) for s in seeds]
    return out


def _records(res, runs_, task, pick):
    recs = []
    for r in runs_:
        c = r.config
        if c["task"] == task and pick(c):
            got = res.get(r.key)
            if got is None or not got["ok"]:
                raise RuntimeError(f"run {r.key} failed: {None if got is None else got.get('error')}; see "
                                   f"its file in runs/ceiling/ (rerun the study to retry it)")
            recs.append(got["result"])
    return recs


def _half(iv):
    return (iv.hi - iv.lo) / 2


def table_rows(args, res, runs_):
    """The report's rows and the records, per task."""
    rows, dump = [], {}
    for task in args.tasks:
        ref = _records(res, runs_, task, lambda c: c["agent"] == "reference")
        const = _records(res, runs_, task, lambda c: c["agent"] == "best_constant")
        doses = next(r.config["doses"] for r in runs_ if r.config["task"] == task
                     and r.config["agent"] == "best_constant")
        dump[task] = {"reference": ref, "best_constant": const, "best_constant_doses": doses, "planner": {}}
        for name, recs in (("reference", ref), (f"best constant {tuple(doses)}", const)):
            rows.append([task, name, "-", len(recs), str(t_interval(returns(recs))), "-", "-", "-",
                         outcomes(recs), f"{np.mean([r['seconds'] for r in recs]):.2f}"])
        prev = None
        for sc in args.scales:
            kw = planner_settings(args, sc)
            recs = _records(res, runs_, task, lambda c, sc=sc: c["agent"] == "planner" and c["scale"] == sc)
            budget = kw["horizon"] * kw["candidates"] * kw["futures"] * kw["iterations"]
            dump[task]["planner"][label(kw)] = {"settings": kw, "budget": budget, "records": recs}
            mean = t_interval(returns(recs))
            change = "-"
            if prev is not None:
                d = paired(recs, prev)
                verdict = "converged" if abs(d.mean) < _half(mean) else "not converged"
                change = f"{d} ({verdict})"
            rows.append([task, f"planner {label(kw)}", budget, len(recs), str(mean), str(paired(recs, ref)),
                         str(paired(recs, const)), change, outcomes(recs),
                         f"{np.mean([r['seconds'] for r in recs]):.1f}"])
            prev = recs
    return rows, dump


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, runs="runs/ceiling")
    ap.set_defaults(workers=1)
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    ap.add_argument("--split", choices=("valid", "test"), default="valid",
                    help="patients: valid while choosing the budget, test once for the final figure")
    ap.add_argument("--n", type=int, default=20, help="patients: the first N of the split's seeds")
    ap.add_argument("--scales", default="1,2,4", help="budgets: multiples of --candidates (doubling)")
    ap.add_argument("--horizon", type=int, default=3, help="doses per planned sequence")
    ap.add_argument("--hold", type=int, default=5, help="control steps each planned dose is held")
    ap.add_argument("--candidates", type=int, default=8, help="candidate sequences per round at scale 1")
    ap.add_argument("--futures", type=int, default=2, help="stochastic futures per candidate")
    ap.add_argument("--iterations", type=int, default=1, help="CEM rounds per decision")
    ap.add_argument("--method", choices=("cem", "shooting"), default="cem")
    ap.add_argument("--fidelity", choices=tuple(FIDELITY), default="fast", help="the planner's copies' fidelity")
    ap.add_argument("--planner-seed", type=int, default=0, help="the planner's own random stream")
    ap.add_argument("--tail", type=int, default=0,
                    help="control steps each rollout goes on after its plan (0: none), dosed by --tail-policy")
    ap.add_argument("--switch-z", type=float, default=0.0,
                    help="leave the tail policy only for a candidate this many standard errors better, paired over "
                         "the futures (0: any better mean; 1.645: one-sided 95 %%)")
    ap.add_argument("--particles", type=int, default=0,
                    help="0: the full-information planner; K >= 2: the observation-only one (agents.BeliefPlanner: "
                         "a belief of K training patients, weighed by the observations; biopsy tasks only)")
    ap.add_argument("--tag", default="",
                    help="appended to the report's name (_<tag>), so that a study of other settings (a longer "
                         "--tail, say) does not overwrite the report of the same split, z and particles")
    ap.add_argument("--tail-policy", choices=("hold", "reference"), default="hold",
                    help="who doses the tail: the plan's last dose held, or the task's reference policy (a "
                         "rollout planner on the reference)")
    args = cli.parse(ap, SCRIPT, argv)
    # the sweep's backend options (local by default: one process per --workers)
    args.backend, args.address, args.cpus_per_run = "local", None, 1
    tasks = args.tasks.split(",")
    bad = [t for t in tasks if t not in TASKS]
    if bad:
        ap.error(f"--tasks: {bad} unknown; allowed: {list(TASKS)}")
    args.tasks = tasks
    if args.tag and not all(c.isalnum() or c in "-." for c in args.tag):
        ap.error(f"--tag = {args.tag!r} is invalid; allowed: letters, digits, '-' and '.'")
    try:
        scales = [int(x) for x in args.scales.split(",")]
    except ValueError:
        ap.error(f"--scales = {args.scales!r} is invalid; allowed: comma-separated integers >= 1")
    if not scales or min(scales) < 1 or sorted(set(scales)) != scales:
        ap.error(f"--scales = {args.scales!r} is invalid; allowed: increasing integers >= 1, e.g. 1,2,4")
    args.scales = scales
    if not 1 <= args.n <= len(SPLITS[args.split]):
        ap.error(f"--n = {args.n} is invalid; allowed: 1..{len(SPLITS[args.split])} ({args.split} patients)")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    from agents import BeliefPlanner, Planner

    if args.particles:
        from tissue_env.envs.therapy_env import make_registered

        exact = [t for t in tasks if make_registered(env_id(t)).unwrapped.config.observation != "biopsy"]
        if exact:
            ap.error(f"--particles: tasks {exact} have exact observations (the planner that sees them is the "
                     f"full-information one); allowed: biopsy tasks only")
    for sc in scales:   # every planner setting checked before any run starts
        try:
            kw = {**planner_settings(args, sc), "tail_policy": None}   # the policy is built per env
            BeliefPlanner(**kw) if kw.get("particles") else Planner(**kw)
        except ValueError as e:
            ap.error(str(e))
    return args


def run_study(args):
    out = Path(args.out)
    seeds = list(SPLITS[args.split][: args.n])
    todo = runs(args, seeds)
    res = run_sweep(todo, episode, Path(args.runs), workers=args.workers, desc="ceiling episodes",
                    **backend_kwargs(args))
    rows, dump = table_rows(args, res, todo)
    name = ("ceiling" if args.split == "test" else "ceiling_valid") \
        + (f"_z{args.switch_z:g}" if args.switch_z else "") + (f"_obs{args.particles}" if args.particles else "") \
        + (f"_{args.tag}" if args.tag else "")
    lines = report.header(
        "How good can a therapy be: the planner's ceiling per task", args.command,
        f"Patients: the first {args.n} of the {args.split} seeds (the same patients in every row), episodes at the "
        f"reference fidelity. Planner: agents.Planner (CEM or random shooting on copies of the live env, which it "
        f"sees whole; its copies at fidelity {args.fidelity!r}, reseeded: it knows the dynamics, not the future's "
        f"noise). Budget = simulated control steps per episode step (horizon x candidates x futures x "
        f"iterations; a tail of T steps adds T x candidates x futures x iterations per decision); a label "
        f"`h<horizon>x<hold>-c<candidates>-f<futures>-i<iterations>[-t<tail><tail policy>[+base]][-z<switch z>]`. "
        f"Returns: mean [95 % t interval]; paired differences seed by seed; 'change' = this budget - the previous "
        f"one (paired), converged when smaller than the half-width of this row's interval. Wall time: seconds per "
        f"episode, one core, shared machine.")
    lines += report.table(["task", "policy", "budget", "n", "return", "- reference", "- best constant",
                           "change from previous budget", "outcomes", "s / episode"], rows)
    report.write(out / f"{name}.md", lines, echo=True)
    from tissue_env._files import write_json

    write_json(out / f"{name}.json", {"command": args.command, "seeds": seeds, "tasks": dump})


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
