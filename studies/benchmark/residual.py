"""Residual agents on the reference policy: PPO learns a correction to the
task's reference doses (``agents.residual``), trained and chosen like the zoo's
agents, then scored on the test patients beside the reference, the best
constant and the planner's ceiling.

    python -m studies.benchmark.residual [--tasks hidden,toxicity] [--seeds 0,1,2] [--steps 150000]
        [--scale 1.0] [--workers 2] [--test 100] [--zero-init] [--rescore-replicates R] [--tag TEXT]
        [--out results]
        [--models models/residual] [--state runs/residual]

Training (one sweep run per (task, seed), resumable from its last
checkpoint: the zoo's :class:`tissue_env.training.zoo_run.ZooRun`): PPO behind
VecNormalize (the protocol's PPO-norm family, its hyper-parameters, the action
noise started at ``exp(LOG_STD)``), on training patients at the zoo's training
fidelity, ``--steps`` env steps; the validation curve (the first 30
validation patients, reference fidelity) every ``--every`` steps *and before
the first update* (the untrained correction is ~0.01 in dose: the reference
nudged; with ``--zero-init`` exactly 0, ``agents.residual.zero_correction``:
the reference itself), the curve's 5 best points scored again on all 100
validation patients (``--rescore-replicates R``: each R times, noise
replicates 0 to R-1, so the choice rides less on one draw of luck) and the
best mean there kept as ``final.zip`` (the long runs' rule).  So the choice can keep the reference (nudged, without
``--zero-init``) where nothing better is found on validation patients; no test
patient is used.  Models: ``<models>/<task>/PPO-norm-residual_s<seed>/`` (default
``models/residual``), unfinished state in ``runs/residual``.

``--test N``: every seed's chosen model on the first N test patients at the
reference fidelity (sweep runs in ``<state>/test``), the mean over seeds per
patient paired with the reference, the best constant and the long runs of the
family chosen on validation (the protocol's other candidate,
``studies.benchmark.choose_protocol``) on the same patients (the leaderboard's records, ``runs/leaderboard``), and on
the ceiling's patients (results/ceiling_z1.645.json) with the ceiling: the gap
closed is (residual - reference) / (ceiling - reference) where the ceiling is
above the reference (told apart).  Writes ``<out>/residual.md`` and ``.json`` (``residual_<tag>`` with
``--tag``)
(the tables too: the leaderboard's "Residual agents" section).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from studies import report
from studies.tasks.sizes import parse_seeds, parse_tasks
from tissue_env import cli
from tissue_env.envs import env_id as task_id
from tissue_env.evaluation import TEST_SEEDS, VALID_SEEDS, outcomes, paired, returns, t_interval
from tissue_env.sweep import Run, run_sweep

SCRIPT = "-m studies.benchmark.residual"
LABEL = "PPO-norm-residual"
LOG_STD = -1.5          # the correction's starting noise: std 0.22 in dose units (at scale 1)
EVERY = 25_000
CEILING = Path("results") / "ceiling_z1.645.json"
LEADERBOARD = Path("runs") / "leaderboard"   # the leaderboard's runs: the baselines' and agents' test records
# a training record counts only for the same run: another budget, start or choice (a config key absent in both
# counts as equal) is trained again, and a test record only for the same model (its fingerprint)
TRAIN_MATCH = ("timesteps", "every", "scale", "hyper", "out", "zero_init", "rescore_replicates")


def hyper():
    """The learner's hyper-parameters: the zoo's PPO ones, the action noise started lower (a correction)."""
    from tissue_env.training.zoo import HYPER

    h = json.loads(json.dumps(HYPER["PPO"]))
    h["policy_kwargs"]["log_std_init"] = LOG_STD
    return h


def train_runs(args):
    """The sweep's training runs, seed-major (every task gets its first seed early).

    :param args: the parsed command line.
    :returns: the list of :class:`tissue_env.sweep.Run`.
    """
    extra = {"zero_init": True} if args.zero_init else {}   # absent by default: the runs before it keep their keys
    if args.rescore_replicates > 1:
        extra["rescore_replicates"] = args.rescore_replicates
    return [Run(f"{t}-{LABEL}-s{s}", {"task": t, "algo": "PPO-norm", "label": LABEL, "timesteps": args.steps,
                                      "every": args.every, "rescore": 5, "hyper": hyper(), "scale": args.scale,
                                      "out": str(args.models), "state": str(args.state), **extra}, s)
            for s in args.seeds for t in args.tasks]


def _run_class():
    from agents.residual import ResidualAgent, reference_base
    from tissue_env.training.zoo_run import ZooRun

    class ResidualRun(ZooRun):
        """A zoo run whose checkpoints act through the reference (scored as residual agents)."""

        scale = 1.0

        def _wrap(self, pol):
            return lambda cfg: ResidualAgent(cfg, pol, reference_base(self.env_id), self.scale)

        def agent(self, model, venv):
            return self._wrap(super().agent(model, venv))

        def load(self, stem):
            return self._wrap(super().load(stem))

    return ResidualRun


def train_one(config, seed):
    """One residual run (a sweep run): train from the last checkpoint if there is one, choose on validation
    patients, write ``final.zip`` / ``final.json`` (with ``residual``: base, task, scale).

    :param config: the run's config (:func:`train_runs`).
    :param seed: the training seed.
    :returns: the sweep result (algorithm, task, seed, env steps, wall time, curve, the model's folder).
    """
    from agents.residual import ResidualEnv, reference_base, zero_correction
    from tissue_env._files import folder_lock
    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.training import torch_threads, zoo
    from tissue_env.training.zoo_run import _finished

    name = Path(config["task"]) / f"{config['label']}_s{seed}"
    out, state = Path(config["out"]) / name, Path(config["state"]) / name
    scale = float(config["scale"])
    with folder_lock(out, "the residual run"):
        spec = zoo._run_spec(config, seed)
        residual = {"base": "reference", "task": spec["env_id"], "options": {}, "scale": scale}
        if config.get("zero_init"):
            residual["zero_init"] = True
        spec["want"]["residual"] = residual
        done = _finished(out, config, seed, spec["want"], spec["norm"])
        keys = ("algo", "task", "seed", "timesteps", "wall_s", "curve")
        if done is not None:
            return {k: done[k] for k in keys} | {"model": str(out)}
        threads = torch_threads()
        Run_ = _run_class()
        run = Run_(out, spec["Algo"], spec["env_id"], list(VALID_SEEDS[:zoo.CURVE_SEEDS]), spec["norm"], state)
        run.scale = scale
        base = reference_base(spec["env_id"])
        model, stop = zoo._learn(run, spec, seed, wrap=lambda env: ResidualEnv(env, base, scale),
                                 point_at_start=True, init=zero_correction if config.get("zero_init") else None)
        selected, stem = zoo._select(run, config)
        probe = ResidualEnv(make_registered(spec["env_id"]), base, scale)
        extra = {"residual": residual, "observation_space": repr(probe.observation_space),
                 "action_space": repr(probe.action_space)}
        return zoo._finish(run, out, spec, seed, model, stop, selected, stem, threads, extra)


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, out="results")
    ap.add_argument("--tasks", default="hidden,toxicity", help="comma-separated task names")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    ap.add_argument("--steps", type=int, default=150_000, help="env steps per training run")
    ap.add_argument("--every", type=int, default=EVERY, help="env steps between validation points")
    ap.add_argument("--scale", type=float, default=1.0, help="the correction's reach in dose units, (0, 1]")
    ap.add_argument("--test", type=int, default=0, help="then the chosen models on the first N test patients")
    ap.add_argument("--tag", default="",
                    help="appended to the report's name (residual_<tag>.md), so that a run of other tasks, models or "
                         "settings does not overwrite the benchmark's residual.md (which the leaderboard reads)")
    ap.add_argument("--zero-init", action="store_true",
                    help="start the correction's action layer at zero (agents.residual.zero_correction), so that "
                         "the curve's first point is the reference exactly, not the reference nudged by ~0.01")
    ap.add_argument("--rescore-replicates", type=int, default=1,
                    help="noise replicates per validation patient when the curve's best points are scored again "
                         "(tissue_env.evaluation.run_episode's replicate): 1, each patient's own episode")
    ap.add_argument("--models", default="models/residual", help="the models' folder (apart from the zoo's: "
                    "the leaderboard's rows are the zoo's agents)")
    ap.add_argument("--state", default="runs/residual", help="the unfinished runs' folder")
    args = cli.parse(ap, SCRIPT, argv)
    args.tasks = parse_tasks(ap, args.tasks)
    args.seeds = parse_seeds(ap, args.seeds)
    if args.steps < 1 or args.every < 1 or args.every > args.steps:
        ap.error(f"--steps = {args.steps} / --every = {args.every} is invalid; allowed: 1 <= --every <= --steps")
    if not 0.0 < args.scale <= 1.0:
        ap.error(f"--scale = {args.scale} is invalid; allowed: a real number in (0, 1]")
    if not 0 <= args.test <= len(TEST_SEEDS):
        ap.error(f"--test = {args.test} is invalid; allowed: 0..{len(TEST_SEEDS)} (test patients)")
    if not 1 <= args.rescore_replicates <= 100:
        ap.error(f"--rescore-replicates = {args.rescore_replicates} is invalid; allowed: an integer in [1, 100]")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    if args.tag and not all(c.isalnum() or c in "-." for c in args.tag):
        ap.error(f"--tag = {args.tag!r} is invalid; allowed: letters, digits, '-' and '.'")
    args.models, args.state = Path(args.models), Path(args.state)
    return args


def _ceiling(task):
    """The ceiling's records of ``task`` on its test patients (results/ceiling_z1.645.json: one planner
    setting), or None."""
    if not CEILING.is_file():
        return None
    try:
        plans = json.loads(CEILING.read_text())["tasks"][task]["planner"]
        (only,) = plans.values()
        return list(only["records"])
    except (ValueError, KeyError, TypeError):
        return None


def score_one(config, seed):
    """One sweep run of the test card: a residual model on the test patients -> ``{"records"}``.

    :param config: ``{"model", "task", "seeds", "model_sha"}`` (the fingerprint: a retrained model's record is
        not reused).
    :param seed: unused.
    :returns: the records.
    """
    from agents.residual import load_residual
    from tissue_env.evaluation import evaluate

    return {"records": evaluate(load_residual(config["model"]), task_id(config["task"]), config["seeds"])}


def test_card(args, results):
    """Every task's residual models (mean over seeds) on the first ``--test`` test patients, paired with the
    reference, the best constant and the chosen family's long runs on the same patients (the leaderboard's runs,
    ``runs/leaderboard``), and with the planner's ceiling on its patients.  The models' scores are sweep runs in
    ``<state>/test`` (resumable).

    :returns: ``(rows, ceiling rows, dump)``.
    """
    from studies.benchmark.headroom import agent_records, baseline_records
    from studies.benchmark.leaderboard import algo_mean
    from tissue_env.training.zoo import LONG_SUFFIX

    seeds = list(TEST_SEEDS[: args.test])
    family = json.loads(Path("results/family_choice.json").read_text())["chosen"]
    from studies.benchmark.leaderboard import model_sha

    todo = [Run(f"{r.config['task']}-{Path(results[r.key]['result']['model']).name}-test{args.test}",
                {"model": results[r.key]["result"]["model"], "task": r.config["task"], "seeds": seeds,
                 "model_sha": model_sha(results[r.key]["result"]["model"])})
            for r in train_runs(args)]
    got = run_sweep(todo, score_one, args.state / "test", workers=args.workers, desc="test", match=("model_sha",))
    rows, head, dump = [], [], {}
    for t in args.tasks:
        mine = [r for r in todo if r.config["task"] == t]
        bad = [r.key for r in mine if not got[r.key]["ok"]]
        if bad:
            raise RuntimeError(f"test runs {bad} failed; rerun to retry them")
        per = [got[r.key]["result"]["records"] for r in mine]
        models = [Path(r.config["model"]) for r in mine]
        res = algo_mean(per)
        ref = baseline_records(LEADERBOARD, t, "reference", seeds)
        const = baseline_records(LEADERBOARD, t, "best_constant", seeds)
        agent, n_agent = agent_records(LEADERBOARD, t, family[t] + LONG_SUFFIX, seeds)
        chosen = [json.loads((m / "final.json").read_text())["selected"]["steps"] for m in models]
        d_ref, d_const, d_agent = paired(res, ref), paired(res, const), paired(res, agent)
        rows.append([t, len(seeds), f"{len(models)} seeds, chosen at {chosen} steps",
                     str(t_interval(returns(res))), str(t_interval(returns(ref))), str(t_interval(returns(const))),
                     f"{t_interval(returns(agent))} ({family[t]}{LONG_SUFFIX}, {n_agent} seeds)",
                     _beats(d_ref), _beats(d_const), _beats(d_agent), outcomes([r for p in per for r in p])])
        entry = {"models": [str(m) for m in models], "chosen_steps": chosen, "residual_per_seed": per,
                 "residual": res, "reference": ref, "best_constant": const, "agent": agent}
        ceil = _ceiling(t)
        by = {r["seed"]: r for r in res}
        if ceil is not None and all(r["seed"] in by for r in ceil):
            rb = {r["seed"]: r for r in ref}
            common = [r["seed"] for r in ceil]
            mine_c, theirs = [by[s] for s in common], [rb[s] for s in common]
            gap = paired(ceil, theirs)
            closed = paired(mine_c, theirs).mean / gap.mean if gap.lo > 0 else None
            head.append([t, len(common), str(gap), str(paired(ceil, mine_c)), _beats(paired(mine_c, theirs)),
                         "-" if closed is None else f"{closed:.2f}"])
            entry["ceiling_patients"] = common
            entry["gap_closed"] = closed
        dump[t] = entry
    return rows, head, dump


def _beats(d):
    return str(d) + (" **beats**" if d.lo > 0 else "")


def run_study(args):
    c0 = time.time()
    todo = train_runs(args)
    res = run_sweep(todo, train_one, args.state / "records", workers=args.workers, desc="residual",
                    match=TRAIN_MATCH)
    failed = [k for k, r in res.items() if not r["ok"]]
    if failed:
        raise RuntimeError(f"runs {failed} failed: {[res[k].get('error', '')[-200:] for k in failed]}; rerun to "
                           f"retry them")
    rows = []
    for r in todo:
        got = res[r.key]["result"]
        meta = json.loads((Path(got["model"]) / "final.json").read_text())
        sel = meta["selected"]
        start = next(c for c in got["curve"] if c["steps"] == 0)
        at0 = next((e for e in sel["rescored"] if e["steps"] == 0), None)
        best = next(e for e in sel["rescored"] if e["steps"] == sel["steps"])
        rows.append([r.config["task"], r.seed, got["timesteps"], f"{got['wall_s'] / 60:.1f}",
                     f"{start['mean']:.2f}", "-" if at0 is None else f"{at0['mean']:.2f}", sel["steps"],
                     f"{best['mean']:.2f} [{best['lo']:.2f}, {best['hi']:.2f}]"])
    lines = report.header(
        "Residual agents on the reference policy", args.command,
        f"PPO-norm learns a correction a in [-1, 1] to the reference's doses (doses = clip(reference + "
        f"{args.scale:g} a, 0, 1); agents.residual), on training patients; validation curve every {args.every} env "
        f"steps and before the first update (step 0: the reference itself, "
        + ("exactly: the correction's action layer started at zero, --zero-init" if args.zero_init else
           "up to the untrained network's ~0.01 output")
        + "); the curve's 5 best points on all 100 validation patients"
        + (f" x {args.rescore_replicates} noise replicates" if args.rescore_replicates > 1 else "")
        + f", the best kept. This call "
        f"{time.time() - c0:.0f} s.")
    lines += report.table(["task", "seed", "env steps", "wall min", "curve at step 0 (30 valid)",
                           "step 0 on 100 valid", "chosen steps", "chosen on 100 valid"], rows)
    dump = {"command": args.command, "runs": {r.key: res[r.key]["result"] for r in todo}}
    if args.test:
        trows, head, tdump = test_card(args, res)
        lines += ["", f"On the first {args.test} test patients (reference fidelity; the residual row is the mean "
                      f"over its seeds, patient by patient; differences paired patient by patient; outcomes over "
                      f"all the seeds' episodes):", ""]
        thead = ["task", "n", "residual", "residual return", "reference", "best constant", "long runs",
                 "residual - reference", "residual - best constant", "residual - long runs", "outcomes (residual)"]
        lines += report.table(thead, trows)
        dump["table"] = {"head": thead, "rows": trows}
        if head:
            lines += ["", f"Against the planner's ceiling ({CEILING}) on its test patients; gap closed = "
                          f"(residual - reference) / (ceiling - reference) where the ceiling is above the "
                          f"reference:", ""]
            chead = ["task", "n", "ceiling - reference", "ceiling - residual", "residual - reference", "gap closed"]
            lines += report.table(chead, head)
            dump["ceiling_table"] = {"head": chead, "rows": head}
        dump["test"] = tdump
    from tissue_env._files import write_json

    name = "residual" + (f"_{args.tag}" if args.tag else "")
    report.write(Path(args.out) / f"{name}.md", lines, echo=True)
    write_json(Path(args.out) / f"{name}.json", dump)
    return dump


def main(argv=None):
    return run_study(parse_args(argv))


if __name__ == "__main__":
    main()
