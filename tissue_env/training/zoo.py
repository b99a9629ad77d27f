"""Train the benchmark's RL agents: every algorithm of :data:`PLAN` on every
therapy task, several training seeds each, resumably (one sweep run per
(task, algorithm, seed), and inside a run from its last checkpoint).

    python -m tissue_env.training.zoo [--tasks resistance,hidden] [--algos PPO,SAC] [--seeds 0,1,2]
        [--scale 1.0] [--long] [--workers 2] [--out models/zoo] [--state runs/zoo]

Protocol (the leaderboard's, tissue_env.evaluation): training episodes draw their
patients from the training split only (the env option ``patients="train"``),
at :data:`TRAIN_FIDELITY`; every ``--every`` env steps a checkpoint is saved
and scored on the first :data:`CURVE_SEEDS` *validation* seeds
(``VALID_SEEDS``) at the reference fidelity: that is the learning curve, and
the checkpoint with the best validation score becomes the run's
``final.zip`` (the last one is kept as ``last.zip``); a long run chooses
in two stages (:func:`rescore`: the curve's best five points scored again
on all 100 validation seeds).  Test patients are met
once, by the leaderboard, per final model.  Budgets (env steps) are fixed
per algorithm in :data:`BUDGET` (times ``--scale``).  ``--long`` trains the
agent family chosen for each task on validation (:data:`LONG_FAMILY`,
results/family_choice.md) until its validation curve has been flat for the
last third of the run (:func:`flat`), at least ``LONG["min_steps"]`` and at
most ``LONG["max_steps"]`` env steps, labelled ``<algo>-long``.

``<algo>-norm`` (``PPO-norm``) is the algorithm behind SB3's VecNormalize on
observations (see :data:`NORM`).  Rewards are scaled by :data:`REWARD_SCALE`
for training only (``tissue_env.envs.wrappers.ScaleReward``); torch runs one
thread (``tissue_env.training.torch_threads``, written in ``final.json``).

Each run writes ``<out>/<task>/<label>_s<seed>/final.zip`` and ``final.json``
(algorithm, env id, its fidelity, observation and action spaces, training
and validation seeds, budget, hyper-parameters, torch threads, wall time,
commit, the learning curve, the chosen checkpoint); ``agents.load_sb3``
reads both and refuses an env whose spaces differ.  While it runs, its
resumable state lives apart from the models, in
``<state>/<task>/<label>_s<seed>/`` (``--state``, default ``runs/zoo``, the
repository's folder of unfinished work: docs/studies.md):
``checkpoints/`` holds a checkpoint per curve point and ``progress.json`` the
curve so far, and the sweep's records of finished runs are in
``<state>/records/``; a stopped run continues from there (:class:`ZooRun`: every file
written to a temporary name and renamed, ``progress.json`` last, so a kill at
any point leaves a run that resumes; a corrupt checkpoint falls back to the one
before it).  One process per ``--out`` and per run folder: a second one is
refused (``FolderLockedError``, naming the folder).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

from tissue_env import cli
from tissue_env.envs import env_id as task_id
from tissue_env.envs.catalog import THERAPY_TASKS
from tissue_env.evaluation import TRAIN_SEEDS, VALID_SEEDS

from .selfplay import SelfPlayClinician  # noqa: F401  (re-exported: the leaderboard scores it)
from .zoo_run import ZooRun, ZooRunWarning, _curve_ok, _finished, _warn, rescore  # noqa: F401  (re-exported)

SCRIPT = "-m tissue_env.training.zoo"
TASKS = THERAPY_TASKS
PLAN = {"resistance": ("PPO", "SAC", "SelfPlayPPO", "PPO-norm"), "toxicity": ("PPO", "SAC", "PPO-norm"),
        "collateral": ("PPO", "SAC", "PPO-norm"), "hidden": ("PPO", "SAC", "RecurrentPPO", "PPO-norm")}
BUDGET = {"PPO": 60_000, "SAC": 30_000, "RecurrentPPO": 60_000,   # env steps per training run
          "SelfPlayPPO": 120_000,   # agent steps: two agents (clinician, tumour) per env step
          "PPO-norm": 120_000}
# "<algo>-norm": the algorithm behind SB3's VecNormalize (observations only: running mean and variance of each
# observation entry, clipped at +-CLIP_OBS standard deviations; rewards left as they are).  The tasks'
# observations mix entries of very different size and spread (a time fraction, doses in [0, 1], cell areas ~1
# whose phenotype signal is a gap of ~0.1, shape indices ~3.8 whose gap is ~0.05), which raw inputs hide from a
# small network.  The frozen statistics are saved in final.json ("obs_norm") and applied by agents.load_sb3.
NORM = "-norm"
CLIP_OBS = 10.0
# larger budgets trained next to the 1x ones (own labels, e.g. PPOx4), added after the first learning curves
# were still rising (docs/benchmark.md); a plain run of this module trains them too, so that the leaderboard
# regenerates from one command
SCALED = (("toxicity", "PPO", 4.0), ("collateral", "SAC", 2.0))
N_ENVS = 4
CURVE_POINTS = 5
CURVE_SEEDS = 30
TRAIN_FIDELITY = "faster"   # validated for these tasks' policies (results/fidelity.md); models before the
                            # validation split were trained at "fast" (their final.json says so)
# the long runs (--long): the family chosen per task on validation seeds (python -m studies.benchmark.choose_family,
# results/family_choice.json), trained until flat(), with LONG_SEEDS training seeds
LONG = {"min_steps": 500_000, "max_steps": 2_000_000, "every": 25_000,
        "rescore": 5}   # the checkpoint: the curve's 5 best points scored again on all VALID_SEEDS (rescore())
LONG_SEEDS = (0, 1, 2, 3, 4)
FAMILY_CHOICE = Path("results") / "family_choice.json"
LONG_SUFFIX = "-long"   # a long run's label: its family + this (e.g. PPO-norm-long)
REWARD_SCALE = 0.1   # training only: returns of O(100) made O(10) for the value nets; the optimum is unchanged
HYPER = {
    "PPO": dict(n_steps=256, batch_size=128, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
                policy_kwargs={"net_arch": [64, 64]}),
    "SAC": dict(learning_starts=1000, buffer_size=100_000, batch_size=128, learning_rate=1e-3, gamma=0.99,
                train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": [64, 64]}),
    "SelfPlayPPO": dict(n_steps=256, batch_size=128, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
                        policy_kwargs={"net_arch": [64, 64]}),
    "RecurrentPPO": dict(n_steps=256, batch_size=128, n_epochs=10, learning_rate=3e-4, gamma=0.99,
                         gae_lambda=0.95, policy_kwargs={"net_arch": [64, 64], "lstm_hidden_size": 64}),
}


def algorithm(name):
    """The SB3 class and policy of a zoo algorithm name (``"PPO-norm"`` is SB3's PPO).

    :param name: e.g. ``"PPO"``, ``"SAC"``, ``"RecurrentPPO"``, ``"PPO-norm"``.
    :returns: ``(class, policy name)``.
    """
    name = name.removesuffix(NORM)
    if name == "RecurrentPPO":
        import sb3_contrib

        return sb3_contrib.RecurrentPPO, "MlpLstmPolicy"
    import stable_baselines3 as sb3

    return getattr(sb3, name), "MlpPolicy"


def commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def flat(curve, min_steps):
    """The stopping rule of a long run: at least ``min_steps`` env steps, and
    the best validation mean of the last third of the run (points after 2/3
    of the steps so far) no higher than the best before it plus that best
    point's 95 % half-width (the validation noise of one point).

    :param curve: the validation curve (``steps``, ``mean``, ``lo``, ``hi`` per point).
    :param min_steps: the least env steps.
    :returns: whether the run stops.
    """
    if not curve or curve[-1]["steps"] < min_steps:
        return False
    cut = 2.0 * curve[-1]["steps"] / 3.0
    before = [c for c in curve if c["steps"] <= cut]
    last = [c for c in curve if c["steps"] > cut]
    if not before or not last:
        return False
    best = max(before, key=lambda c: c["mean"])
    half = (best["hi"] - best["lo"]) / 2.0 if math.isfinite(best["hi"] - best["lo"]) else 0.0
    return max(c["mean"] for c in last) <= best["mean"] + half


def _validation_callback(run, every, stop):
    """The SB3 callback of a zoo run: every ``every`` env steps, :meth:`ZooRun.point` (checkpoint, validation
    score, ``progress.json``, ``best.zip``); training stops when ``stop(curve)`` says so."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Curve(BaseCallback):
        def __init__(self):
            super().__init__(0)
            self.next = (run.model_steps() // every + 1) * every

        def _on_step(self):
            if self.model.num_timesteps < self.next:
                return True
            self.next += every
            run.point(self.model)
            return not stop(run.curve)

    return _Curve()


def train_one(config, seed):
    """One training run (a sweep run): train (from the last checkpoint if there is one), score each
    checkpoint on validation patients, keep the best as ``final.zip``, save its metadata.  A run whose
    ``final.json`` already records this config (a finished run whose sweep result was lost or set aside) is
    not trained again: its result is read back.  One process per run folder: a second one is refused
    (:class:`tissue_env._files.FolderLockedError`, naming the folder).  Every file is written to a
    temporary name and renamed; the last steps are ``final.json``, then ``progress.json`` and the
    checkpoints are removed, so a kill at any point leaves a run that resumes or is finished.

    :param config: the sweep run's config (task, algo, timesteps, out; label, hyper, min_steps, every,
        rescore, rescore_replicates, fidelity, n0 (a lesion size's id, ``tissue_env.envs.size_id``) optional).
    :param seed: the training seed.
    :returns: the sweep result (algorithm, task, seed, env steps, wall time, curve, the model's folder).
    """
    if config["algo"] == "SelfPlayPPO":
        from .selfplay import train_self_play

        return train_self_play(config, seed)
    from tissue_env._files import folder_lock

    name = Path(config["task"]) / f"{config.get('label', config['algo'])}_s{seed}"
    out = Path(config["out"]) / name
    with folder_lock(out, "the zoo run"):
        return _train_one(config, seed, out, Path(config.get("state") or config["out"]) / name)


def _train_one(config, seed, out, state):
    """A zoo run in its locked folder ``out``, its unfinished files in ``state`` (``out`` itself when the
    config names no ``state``): read back if finished, else train (resuming) and write its files."""
    from tissue_env.training import torch_threads

    spec = _run_spec(config, seed)
    for tmp in out.glob(".*.tmp*"):   # a copy a kill left unfinished (tissue_env._files)
        tmp.unlink(missing_ok=True)
    done = _finished(out, config, seed, spec["want"], spec["norm"])
    if done is not None:   # finished before (its sweep result lost): the leftovers of its last steps go
        (state / "progress.json").unlink(missing_ok=True)
        shutil.rmtree(state / "checkpoints", ignore_errors=True)
        _drop_empty(state, out)
        return {k: done[k] for k in ("algo", "task", "seed", "timesteps", "wall_s", "curve")} | {"model": str(out)}
    threads = torch_threads()
    run = ZooRun(out, spec["Algo"], spec["env_id"], list(VALID_SEEDS[:CURVE_SEEDS]), spec["norm"], state)
    model, stop = _learn(run, spec, seed)
    selected, stem = _select(run, config)
    return _finish(run, out, spec, seed, model, stop, selected, stem, threads)


def _run_spec(config, seed):
    """What a sweep run's config asks for: task, algorithm (class, policy), budget, minimum, curve spacing,
    fidelity, hyper-parameters, and ``want``, the entries a finished run's ``final.json`` must match.

    :param config: the sweep run's config.
    :param seed: the training seed.
    :returns: a dict of those.
    """
    from tissue_env.envs import size_id

    task, algo, budget = config["task"], config["algo"], int(config["timesteps"])
    Algo, policy = algorithm(algo)
    hyper = config.get("hyper") or HYPER[algo.removesuffix(NORM)]   # a tuning trial brings its own
    n0 = config.get("n0")   # a lesion size's variant (tissue_env.envs.size_id), None: the task's own id
    env_id = task_id(task) if n0 is None else size_id(task, int(n0))
    spec = {"task": task, "algo": algo, "budget": budget, "min_steps": int(config.get("min_steps", budget)),
            "every": int(config.get("every", max(1, budget // CURVE_POINTS))), "env_id": env_id,
            "label": config.get("label", algo), "fidelity": config.get("fidelity", TRAIN_FIDELITY),
            "norm": algo.endswith(NORM), "Algo": Algo, "policy": policy, "hyper": hyper}
    spec["want"] = {"algo": algo, "label": spec["label"], "seed": seed, "budget": budget,
                    "min_steps": spec["min_steps"], "train_fidelity": spec["fidelity"], "curve_split": "valid",
                    "hyper": json.loads(json.dumps(hyper))}
    if n0 is not None:
        spec["want"]["env"] = env_id
    return spec


def _learn(run, spec, seed, wrap=None, point_at_start=False, init=None):
    """Train the run to its budget (or until its validation curve is flat), resuming from its newest
    checkpoint that loads; every curve point is a checkpoint (:meth:`ZooRun.point`).

    :param run: the :class:`ZooRun`.
    :param spec: :func:`_run_spec`'s dict.
    :param seed: the training seed.
    :param wrap: None, or ``wrap(env) -> env`` applied to each training env inside its Monitor (which
        keeps logging the task's own returns), e.g. a residual learner's action map.
    :param point_at_start: score the untrained model as the curve's first point (steps 0), so that the
        checkpoint choice can keep it (a residual learner's start is its base policy).
    :param init: None, or ``init(model)`` applied to a new model before its first point (not on a resume),
        e.g. ``agents.residual.zero_correction``.
    :returns: ``(model, stop)``: the trained model and the flat-curve rule.
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.envs.wrappers import ScaleReward

    env_id, fidelity, budget, min_steps = spec["env_id"], spec["fidelity"], spec["budget"], spec["min_steps"]

    def make():   # the monitor logs unscaled returns
        env = Monitor(make_registered(env_id, fidelity=fidelity, patients="train"))
        return ScaleReward(env if wrap is None else wrap(env), REWARD_SCALE)

    venv = DummyVecEnv([make for _ in range(N_ENVS)])
    model = run.resume(venv) if run.curve else None
    if model is not None:
        venv.seed(seed + 7919 * model.num_timesteps)   # fresh patients after a restart, still reproducible
    else:
        if spec["norm"]:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=CLIP_OBS)
        venv.seed(seed)
        model = spec["Algo"](spec["policy"], venv, seed=seed, device="cpu", verbose=0, **spec["hyper"])
        if init is not None:
            init(model)
        if point_at_start:
            run.point(model)
    stop = (lambda curve: flat(curve, min_steps)) if min_steps < budget else (lambda curve: False)
    if model.num_timesteps < budget and not stop(run.curve):
        model.learn(total_timesteps=budget - model.num_timesteps, reset_num_timesteps=False,
                    callback=_validation_callback(run, spec["every"], stop))
    if not run.curve or run.curve[-1]["steps"] < model.num_timesteps:
        run.point(model)
    venv.close()
    return model, stop


def _select(run, config):
    """The checkpoint a finished run keeps: the curve's best validation mean, or with ``rescore`` the best of
    the curve's ``rescore`` best points scored again on more validation seeds.

    :param run: the :class:`ZooRun`.
    :param config: the sweep run's config.
    :returns: ``(selected, stem)``: the choice as ``final.json`` records it, and the checkpoint's stem.
    """
    best = max(run.curve, key=lambda c: c["mean"])
    selected = {"steps": best["steps"], "rule": "best validation mean of the curve's checkpoints"}
    stem = run.best_stem()
    if config.get("rescore"):
        k = int(config["rescore"])
        seeds = list(VALID_SEEDS[:int(config.get("rescore_seeds", len(VALID_SEEDS)))])
        reps = int(config.get("rescore_replicates", 1))
        stem, steps, scored = rescore(run, k, seeds, replicates=reps)
        on = f"{len(seeds)} validation seeds" + (f" x {reps} noise replicates" if reps > 1 else "")
        selected = {"steps": steps, "rule": f"the curve's {k} best points (on {len(run.seeds)} validation "
                    f"seeds) scored again on {on}; the best mean there",
                    "rescore_seeds": [seeds[0], seeds[-1]], "rescored": scored}
        if reps > 1:
            selected["rescore_replicates"] = reps
    return selected, stem


def _finish(run, out, spec, seed, model, stop, selected, stem, threads, extra=None):
    """Write the finished run: ``last.zip``, ``final.zip`` (+ ``vecnormalize.pkl``), then ``final.json``
    (from then on the run is finished), then remove ``progress.json`` and the checkpoints.

    :param extra: entries written into ``final.json`` over the usual ones (a residual run's ``residual`` and
        its own spaces), or None.
    :returns: the sweep result (algorithm, task, seed, env steps, wall time, curve, the model's folder).
    """
    from tissue_env._files import copy_file, write_json
    from tissue_env.envs.therapy_env import make_registered

    algo, env_id = spec["algo"], spec["env_id"]
    copy_file(run.ckpt / f"{run.last_stem()}.zip", out / "last.zip")
    copy_file(run.ckpt / f"{stem}.zip", out / "final.zip")
    stats = None
    if spec["norm"]:
        stats = run.stats(stem)
        copy_file(run.ckpt / f"{stem}_vecnormalize.pkl", out / "vecnormalize.pkl")
    probe = make_registered(env_id)
    meta = {"algo": algo, "sb3_algo": algo.removesuffix(NORM), "label": spec["label"], "env": env_id,
            "task": spec["task"], "train_fidelity": spec["fidelity"], "patients": "train",
            "observation_space": repr(probe.observation_space), "action_space": repr(probe.action_space),
            "seed": seed, "train_seeds": [TRAIN_SEEDS[0], TRAIN_SEEDS[-1]], "timesteps": int(model.num_timesteps),
            "budget": spec["budget"], "min_steps": spec["min_steps"],
            "stopped": "flat" if stop(run.curve) else "budget", "selected": selected,
            "n_envs": N_ENVS, "reward_scale": REWARD_SCALE, "hyper": spec["hyper"], "obs_norm": stats,
            "wall_s": run.wall, "commit": commit(), "torch_threads": threads,
            "curve_seeds": [run.seeds[0], run.seeds[-1]], "curve_split": "valid", "curve": run.curve,
            "resumes": run.resumes} | dict(extra or {})
    write_json(out / "final.json", meta, indent=1)   # the run is finished from here on (_finished)
    run.progress.unlink(missing_ok=True)
    shutil.rmtree(run.ckpt, ignore_errors=True)
    _drop_empty(run.state, out)
    return {k: meta[k] for k in ("algo", "task", "seed", "timesteps", "wall_s", "curve")} | {"model": str(out)}


def _drop_empty(state, out):
    """Remove a finished run's state folder (and its task folder) once empty, unless it is the model's."""
    for folder in (state, state.parent):
        if folder.resolve() in (out.resolve(), out.parent.resolve()):
            return
        try:
            folder.rmdir()
        except OSError:   # not empty (another run's state, a leftover): kept
            return


def runs(tasks, algos, seeds, scale, out, state=None):
    """One run per (task, algorithm, seed); a budget other than BUDGET (``scale`` != 1) is its own agent,
    labelled e.g. ``PPOx4`` (its own models and results, next to the 1x ones).  Each config says
    ``curve_split: "valid"`` and :func:`main` matches on it: a stored result of a run trained before the
    validation split (curves and checkpoint scored on test seeds, no such key) is not this run's result,
    and the run is trained again.

    :param tasks: task names.
    :param algos: algorithm names (those of :data:`PLAN` for a task are run).
    :param seeds: training seeds.
    :param scale: the budget's multiple of :data:`BUDGET`.
    :param out: the models' folder.
    :param state: the folder of the runs' unfinished state (None: inside each run's model folder).
    :returns: the sweep's runs.
    """
    from tissue_env.sweep import Run

    where = {"out": str(out)} | ({} if state is None else {"state": str(state)})
    tag = "" if scale == 1 else f"x{scale:g}"
    return [Run(f"{t}-{a}{tag}-s{s}", {"task": t, "algo": a, "label": f"{a}{tag}",
                                         "timesteps": int(BUDGET[a] * scale), "curve_split": "valid",
                                         **where}, s)
            for t in tasks for a in PLAN[t] if a in algos for s in seeds]


def plan(tasks, algos, seeds, scale, out, state=None):
    """The runs of one call: :func:`runs` at ``scale``, and at scale 1 also the :data:`SCALED` agents.

    :param tasks: task names.
    :param algos: algorithm names.
    :param seeds: training seeds.
    :param scale: the budget's multiple.
    :param out: the models' folder.
    :param state: the folder of the runs' unfinished state (None: inside each run's model folder).
    :returns: the sweep's runs.
    """
    todo = runs(tasks, algos, seeds, scale, out, state)
    if scale == 1:
        todo += [r for t, a, k in SCALED if t in tasks and a in algos for r in runs([t], [a], seeds, k, out, state)]
    return todo


DEFAULT_ALGOS = "PPO,SAC,RecurrentPPO,SelfPlayPPO,PPO-norm"


def long_runs(tasks, seeds, out, choice=FAMILY_CHOICE, state=None):
    """The long runs: per task the family of ``choice`` (results/family_choice.json), labelled
    ``<algo>-long``, trained until :func:`flat` between ``LONG["min_steps"]`` and ``LONG["max_steps"]``.

    :param tasks: task names.
    :param seeds: training seeds.
    :param out: the models' folder.
    :param choice: the family choice's JSON.
    :param state: the folder of the runs' unfinished state (None: inside each run's model folder).
    :returns: the sweep's runs, seed-major.
    """
    from tissue_env.sweep import Run

    where = {"out": str(out)} | ({} if state is None else {"state": str(state)})
    chosen = json.loads(Path(choice).read_text())["chosen"]
    missing = [t for t in tasks if t not in chosen]
    if missing:
        raise SystemExit(f"{choice}: no family chosen for {missing}; run python -m studies.benchmark.choose_family")
    return [Run(f"{t}-{chosen[t]}{LONG_SUFFIX}-s{s}", {"task": t, "algo": chosen[t], "label": chosen[t] + LONG_SUFFIX,
                                                "timesteps": LONG["max_steps"], "min_steps": LONG["min_steps"],
                                                "every": LONG["every"], "rescore": LONG["rescore"],
                                                **where}, s)
            for s in seeds for t in tasks]   # seed-major: every task gets its first seeds early


def main(argv=None):
    """Train the zoo (``--help``): every run of the plan, resumable, one process per ``--out``.

    :param argv: the command line (default: ``sys.argv[1:]``).
    :returns: the sweep's results per run key.
    """
    from tissue_env.sweep import backend_kwargs, run_sweep

    ap = cli.parser(__doc__, out="models/zoo", workers=True, sweep=True)
    ap.add_argument("--state", default="runs/zoo",
                    help="folder of the unfinished runs' checkpoints and the sweep's records (default: runs/zoo)")
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--algos", default=DEFAULT_ALGOS)
    ap.add_argument("--seeds", default=None, help="training seeds (default 0,1,2; with --long LONG_SEEDS)")
    ap.add_argument("--scale", type=float, default=1.0, help="budget factor (1 = BUDGET)")
    ap.add_argument("--long", action="store_true",
                    help="the long runs of the family chosen on validation (LONG; seeds default LONG_SEEDS)")
    args = cli.parse(ap, SCRIPT, argv)
    tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in tasks if t not in PLAN]
    if bad:
        raise SystemExit(f"--tasks: {bad} unknown; allowed: {list(PLAN)}")
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else None
    if args.long:
        todo = long_runs(tasks, seeds or LONG_SEEDS, args.out, state=args.state)
    else:
        todo = plan(tasks, args.algos.split(","), seeds or [0, 1, 2], args.scale, args.out, args.state)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tissue_env._files import folder_lock

    # a second zoo on either folder is refused, not shared
    with folder_lock(args.out, f"the zoo's --out ({SCRIPT})"), folder_lock(args.state, f"the zoo's --state ({SCRIPT})"):
        res = run_sweep(todo, train_one, Path(args.state) / "records", workers=args.workers, desc="training",
                        match=() if args.long else ("curve_split",), **backend_kwargs(args))
    for k, r in sorted(res.items()):
        if "error" in r:
            print(f"{k}: FAILED {r['error'].splitlines()[-1]}")
        else:
            r = r["result"]
            print(f"{k}: {r['timesteps']} steps in {r['wall_s']:.0f} s; final curve point {r['curve'][-1]['mean']:.1f}")
    return res


if __name__ == "__main__":
    main()
