"""Hyper-parameter search for the zoo's families, on validation patients
only (Optuna, TPE sampler, resumable).

    python -m tissue_env.training.tune --task hidden --family PPO-norm [--trials 20] [--budget 100000]
        [--valid 30] [--out runs/tune]

A trial samples hyper-parameters (:func:`space`), trains one zoo run
(tissue_env.training.zoo.train_one: training patients, the training
fidelity, 4 checkpoints scored on ``--valid`` validation seeds) for
``--budget`` env steps, and its objective is the run's selected checkpoint's
validation mean (the same rule that picks a run's ``final.zip``).  The study
lives in ``<out>/<task>-<family>.db`` (SQLite): a stopped search resumes
where it was (its sampler seeded by the trials it holds, so the new trials
are new draws), a finished trial is never trained again, and the interrupted
one restarts once (:func:`retry_interrupted`, and Optuna's heartbeat,
:func:`storage`).  One process per search: a second one on the same
``--out``, task and family is refused with a message naming the folder
(:func:`tissue_env._files.folder_lock` on ``<out>/<task>-<family>.lock/``),
so the trials are not run twice and the baseline is trained once.  Writes
``<out>/<task>-<family>.json`` (every trial, the best parameters as SB3
keyword arguments, the budget spent, and the baseline: the zoo's own
``HYPER`` trained and scored the same way, which a search result must beat
to be worth adopting): a zoo run takes them as its config's ``hyper``
(written in its ``final.json``).  The long runs started before any search
use :data:`zoo.HYPER`.  No test patient is used.
"""
from __future__ import annotations

import json
import math
import shutil
import warnings
from pathlib import Path

from tissue_env import cli
from tissue_env._files import folder_lock, write_json

SCRIPT = "-m tissue_env.training.tune"
HEARTBEAT_S, GRACE_S = 60, 180   # a trial beats every minute; three missed beats mean its process is gone
ARCHS = {"64x64": [64, 64], "128x128": [128, 128], "256x256": [256, 256]}


def space(trial, family):
    """The sampled hyper-parameters of one trial (SB3 keyword arguments)."""
    arch = ARCHS[trial.suggest_categorical("net_arch", list(ARCHS))]
    lr = trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True)
    gamma = trial.suggest_categorical("gamma", [0.98, 0.99, 0.995])
    if family.removesuffix("-norm") in ("PPO", "RecurrentPPO"):
        hyper = dict(n_steps=trial.suggest_categorical("n_steps", [128, 256, 512]),
                     batch_size=trial.suggest_categorical("batch_size", [64, 128, 256]),
                     n_epochs=trial.suggest_categorical("n_epochs", [5, 10, 20]), learning_rate=lr, gamma=gamma,
                     gae_lambda=trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
                     ent_coef=trial.suggest_float("ent_coef", 1e-5, 1e-2, log=True),
                     clip_range=trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
                     policy_kwargs={"net_arch": arch})
        if family == "RecurrentPPO":
            hyper["policy_kwargs"]["lstm_hidden_size"] = 64
        return hyper
    return dict(learning_starts=1000, buffer_size=100_000, batch_size=trial.suggest_categorical("batch_size",
                                                                                                [64, 128, 256]),
                learning_rate=lr, gamma=gamma, tau=trial.suggest_categorical("tau", [0.005, 0.01, 0.02]),
                train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": arch})


def _train(task, family, budget, folder, hyper, seed):
    """One trial's zoo run from scratch (an interrupted one starts again) -> (its best validation point,
    the zoo's result); ``hyper`` None: the zoo's own HYPER."""
    from tissue_env.training import zoo

    shutil.rmtree(folder, ignore_errors=True)
    config = {"task": task, "algo": family, "label": family, "timesteps": budget, "every": max(1, budget // 4),
              "out": str(folder)}
    res = zoo.train_one(config if hyper is None else dict(config, hyper=hyper), seed)
    return max(c["mean"] for c in res["curve"]), res


def objective(task, family, budget, out):
    def run(trial):
        best, res = _train(task, family, budget, out / "trials" / f"{task}-{family}-{trial.number}",
                           space(trial, family), trial.number)
        trial.set_user_attr("curve", res["curve"])
        trial.set_user_attr("wall_s", res["wall_s"])
        return best

    return run


BASELINE_KEYS = ("value", "hyper", "curve", "wall_s")


class BaselineWarning(UserWarning):
    """A cached baseline.json could not be used and the baseline is trained again (the message says why)."""


def _read_baseline(done):
    """The cached baseline in ``done``, or None (with a :class:`BaselineWarning` naming the file) when it is
    unreadable or malformed: a kill while it was written (before it was written atomically), or an edit."""
    try:
        got = json.loads(done.read_text())
    except (OSError, ValueError) as e:
        why = f"unreadable ({type(e).__name__}: {str(e)[:100]})"
    else:
        if not isinstance(got, dict) or any(k not in got for k in BASELINE_KEYS):
            why = f"not a baseline (allowed: a JSON object with {list(BASELINE_KEYS)})"
        elif isinstance(got["value"], bool) or not isinstance(got["value"], (int, float)) or \
                not math.isfinite(got["value"]):
            why = f"value = {got['value']!r:.40} is invalid (allowed: a finite number)"
        else:
            return got
    warnings.warn(f"{done} is {why}: the baseline is trained again", BaselineWarning, stacklevel=3)
    return None


def baseline(task, family, budget, out):
    """The zoo's own :data:`zoo.HYPER` trained and scored exactly as a trial (same budget, checkpoints and
    validation seeds): what a search result must beat to be worth adopting.  Cached in
    ``<out>/trials/<task>-<family>-baseline/baseline.json`` (written atomically); a stopped one starts again,
    and so does one whose baseline.json cannot be used (a :class:`BaselineWarning` names the file and why).

    :param task: the zoo task.
    :param family: the zoo family.
    :param budget: env steps.
    :param out: the search's folder (a :class:`~pathlib.Path`).
    :returns: ``{"value", "hyper", "curve", "wall_s"}``.
    """
    from tissue_env.training import zoo

    folder = out / "trials" / f"{task}-{family}-baseline"
    done = folder / "baseline.json"
    if done.exists():
        got = _read_baseline(done)
        if got is not None:
            return got
    value, res = _train(task, family, budget, folder, None, 0)   # seed 0, as trial 0
    got = {"value": value, "hyper": zoo.HYPER[family.removesuffix(zoo.NORM)], "curve": res["curve"],
           "wall_s": res["wall_s"]}
    done.parent.mkdir(parents=True, exist_ok=True)
    write_json(done, got, indent=1)
    return got


def retry_interrupted(study):
    """Fail every trial the study holds as RUNNING and queue its parameters once more (Optuna's
    ``RetryHeartbeatStaleTrialCallback``, which counts the retries: a trial restarts once).  Called with the
    search's lock held, so that a RUNNING trial is one whose process is gone, however recently it beat (the
    heartbeat alone waits :data:`GRACE_S`, and a search resumed sooner left the trial RUNNING for good).

    :param study: the Optuna study.
    :returns: the numbers of the trials failed.
    """
    import optuna

    storage = study._storage
    retry = storage.get_heartbeat_stale_trial_callback() if hasattr(storage, "get_heartbeat_stale_trial_callback") \
        else None
    failed = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        try:
            storage.set_trial_state_values(t._trial_id, state=optuna.trial.TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
        failed.append(t.number)
        if retry is not None:
            retry(study, storage.get_trial(t._trial_id))
    return failed


def storage(path):
    """The study's SQLite storage with Optuna's trial heartbeat: a trial whose process died (killed, machine
    restarted) stops beating, the next trial start marks it failed after :data:`GRACE_S` and queues its
    parameters once more (``RetryHeartbeatStaleTrialCallback``), so an interrupted trial restarts once."""
    import optuna

    with warnings.catch_warnings():   # Optuna marks the heartbeat experimental (since 2.9)
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(
            f"sqlite:///{path}", heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_S,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1))


def main(argv=None):
    """The search's command line (the module docstring).

    :param argv: the arguments (default: the process's).
    :returns: the summary written to ``<out>/<task>-<family>.json``.
    :raises FolderLockedError: another process runs the same search on this ``--out``.
    """
    from tissue_env.training import zoo

    ap = cli.parser(__doc__, out="runs/tune")
    ap.add_argument("--task", required=True, choices=list(zoo.TASKS))
    ap.add_argument("--family", required=True, choices=["PPO", "PPO-norm", "SAC", "RecurrentPPO"])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--budget", type=int, default=100_000, help="env steps per trial")
    ap.add_argument("--valid", type=int, default=30, help="validation seeds per checkpoint")
    args = cli.parse(ap, SCRIPT, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"{args.task}-{args.family}"
    with folder_lock(out / f"{name}.lock", f"the search {name} (its study, trials and baseline in {out})"):
        return _search(args, out, name)


def _search(args, out, name):
    import optuna

    from tissue_env.training import zoo

    zoo.CURVE_SEEDS = args.valid
    study = optuna.create_study(study_name=name, storage=storage(out / (name + ".db")), direction="maximize",
                                load_if_exists=True)
    again = retry_interrupted(study)
    if again:
        cli.say(f"{name}: trial(s) {again} were left running by a process that is gone: each is trained again "
                f"once")
    # seeded by the trials already in the study: a resumed search with the first call's seed would draw the
    # first call's parameters again (TPE's start-up trials are random draws from the seeded generator)
    study.sampler = optuna.samplers.TPESampler(seed=len(study.trials))
    done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    if done < args.trials:
        study.optimize(objective(args.task, args.family, args.budget, out), n_trials=args.trials - done)
    trials = [{"number": t.number, "value": t.value, "params": t.params, "wall_s": t.user_attrs.get("wall_s")}
              for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    base = baseline(args.task, args.family, args.budget, out)
    best = study.best_trial
    summary = {"command": args.command, "task": args.task, "family": args.family, "budget_per_trial": args.budget,
               "trials": trials, "best": {"value": best.value, "params": best.params,
                                          "hyper": space(optuna.trial.FixedTrial(best.params), args.family)},
               "baseline": {k: base[k] for k in ("value", "hyper", "wall_s")},
               "best_minus_baseline": best.value - base["value"],
               "env_steps_spent": args.budget * (len(trials) + 1), "valid_seeds": args.valid}
    write_json(out / f"{name}.json", summary, indent=1)
    print(json.dumps(summary["best"], indent=1))
    return summary


if __name__ == "__main__":
    main()
