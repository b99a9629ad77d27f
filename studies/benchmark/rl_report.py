"""The leaderboard's RL-paper aggregates (Agarwal et al., NeurIPS 2021, with
the ``rliable`` package) and its per-run scores file.

Normalised score of a run on a task: ``(mean return - no therapy) /
(reference - no therapy)``, the means over the task's test seeds (0 = no
therapy, 1 = the task's reference policy).  Across the four tasks, for every
algorithm with runs on all of them: the interquartile mean (IQM) and the
optimality gap (the mean shortfall below 1) of the runs' scores with 95 %
stratified-bootstrap intervals over training seeds (``rly.get_interval_estimates``),
the probability of improvement over the reference and over the best constant
dose (deterministic policies: one run each), and a performance profile
(fraction of runs whose score exceeds tau).  ``chosen-long`` is the
benchmark's protocol agent as one algorithm: on each task the long runs of
the family chosen there on validation patients (``PPO-norm-long``, ``SAC-long``).

``scores.json`` (schema ``tissue_env.scores/1``): ``tasks`` ({task: env id,
the no-therapy and reference means that set the scale, the best constant's
mean}) and ``runs``: one object per (algorithm, training seed, task) with
``algorithm`` (the leaderboard's label: ``PPO-norm``, ``SAC-long``, ...;
scripted policies by name, ``training_seed`` null), ``training_seed``,
``budget`` (env steps trained; null for scripted), ``commit`` (of the
training run), ``task``, ``env_id``, ``split`` ("test"), ``episodes`` (per
test seed: ``seed``, ``return``, ``score``) and ``mean_return``, ``score``.
``rliable_matrix(scores, algorithm)`` gives the (runs x tasks) matrix
rliable takes.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tissue_env.training.zoo import LONG_SUFFIX

SCHEMA = "tissue_env.scores/1"
REPS = 20_000


def scale(per):
    """(zero, one) of a task from its records: the no-therapy and reference mean returns."""
    zero = float(np.mean([r["return"] for r in per["no_therapy"]]))
    one = float(np.mean([r["return"] for r in per["reference"]]))
    return zero, one


def run_entry(algorithm, seed, task, env_id, records, zero, one, meta=None):
    eps = [{"seed": int(r["seed"]), "return": float(r["return"]), "score": (float(r["return"]) - zero) / (one - zero)}
           for r in records]
    mean = float(np.mean([e["return"] for e in eps]))
    return {"algorithm": algorithm, "training_seed": seed, "budget": (meta or {}).get("timesteps"),
            "commit": (meta or {}).get("commit"), "task": task, "env_id": env_id, "split": "test",
            "episodes": eps, "mean_return": mean, "score": (mean - zero) / (one - zero)}


CHOSEN_LONG = "chosen-long"   # aggregates: the ``<family>-long`` runs of each task as one algorithm


def rliable_matrix(scores, algorithm, tasks):
    """The (training seeds x tasks) matrix of an algorithm's normalised scores (rows: seeds present on every
    task, in seed order); None if some task has no run."""
    by = {}
    for r in scores["runs"]:
        if r["algorithm"] == algorithm:
            by.setdefault(r["task"], {})[r["training_seed"]] = r["score"]
    if any(t not in by for t in tasks):
        return None
    seeds = sorted(set.intersection(*(set(by[t]) for t in tasks)), key=lambda s: (s is None, s))
    if not seeds:
        return None
    return np.array([[by[t][s] for t in tasks] for s in seeds], dtype=np.float64)


def aggregates(scores, tasks, plot=None, reps=REPS, seed=0):
    """IQM, optimality gap and probabilities of improvement per algorithm (dict), and the performance profile
    plot written to ``plot``; the same for the same ``seed``.  rliable (1.2) draws its bootstrap indices from
    numpy's global generator, whatever ``random_state`` it is given (arch 7 deprecates that argument), so the
    global generator is seeded for the call and given back as it was."""
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        return _aggregates(scores, tasks, plot, reps, seed)
    finally:
        np.random.set_state(saved)


def _aggregates(scores, tasks, plot, reps, seed):
    from rliable import library as rly
    from rliable import metrics

    algos = sorted({r["algorithm"] for r in scores["runs"]})
    mats = {a: m for a in algos if (m := rliable_matrix(scores, a, tasks)) is not None}
    # the protocol's agent: per task the long runs of the family chosen on validation (PPO-norm-long on one
    # task, SAC-long on another), as one algorithm across the tasks
    chosen = {"runs": [dict(r, algorithm=CHOSEN_LONG) for r in scores["runs"]
                       if str(r["algorithm"]).endswith(LONG_SUFFIX)]}
    if (m := rliable_matrix(chosen, CHOSEN_LONG, tasks)) is not None:
        mats[CHOSEN_LONG] = m
    if not mats:
        return {}
    rs = np.random.RandomState(seed)

    def agg(x):
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_optimality_gap(x)])

    point, ci = rly.get_interval_estimates(mats, agg, reps=reps, random_state=rs)
    out = {a: {"runs": int(m.shape[0]), "iqm": float(point[a][0]), "iqm_ci": [float(v) for v in ci[a][:, 0]],
               "optimality_gap": float(point[a][1]), "optimality_gap_ci": [float(v) for v in ci[a][:, 1]]}
           for a, m in mats.items()}
    for other in ("reference", "best_constant"):
        if other not in mats:
            continue
        pairs = {a: (m, mats[other]) for a, m in mats.items() if a not in ("reference", "best_constant")}
        if not pairs:
            continue
        p, pci = rly.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=min(reps, 2000),
                                            random_state=rs)
        for a in pairs:
            out[a][f"p_improve_{other}"] = float(np.squeeze(p[a]))
            out[a][f"p_improve_{other}_ci"] = [float(v) for v in np.squeeze(pci[a])]
    if plot is not None:
        profile_plot(mats, plot, rs)
    return out


def profile_plot(mats, path, rs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    lo = min(-1.0, float(min(m.min() for m in mats.values())))
    taus = np.linspace(max(lo, -3.0), 1.2, 101)
    prof, prof_ci = rly.create_performance_profile(mats, taus, reps=2000)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    plot_utils.plot_performance_profiles(prof, taus, performance_profile_cis=prof_ci, ax=ax,
                                         colors=dict(zip(mats, plt.cm.tab10.colors)),
                                         xlabel=r"normalised score $\tau$ (0 = no therapy, 1 = reference)",
                                         ylabel=r"fraction of runs with score $> \tau$")
    ax.axvline(0, color="k", lw=0.6)
    ax.axvline(1, color="k", lw=0.6, ls=":")
    ax.legend([plt.Line2D([], [], color=plt.cm.tab10.colors[i]) for i in range(len(mats))], list(mats),
              fontsize=7, loc="lower left")
    ax.set_title("Performance profiles over the four therapy tasks (runs x tasks)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def table(aggs):
    """Markdown rows of the aggregates."""
    from studies import report

    def ci(v):
        return f"[{v[0]:.2f}, {v[1]:.2f}]"

    rows = []
    for a, g in sorted(aggs.items(), key=lambda kv: -kv[1]["iqm"]):
        rows.append([a, g["runs"], f"{g['iqm']:.2f} {ci(g['iqm_ci'])}",
                     f"{g['optimality_gap']:.2f} {ci(g['optimality_gap_ci'])}",
                     f"{g['p_improve_reference']:.2f} {ci(g['p_improve_reference_ci'])}"
                     if "p_improve_reference" in g else "-",
                     f"{g['p_improve_best_constant']:.2f} {ci(g['p_improve_best_constant_ci'])}"
                     if "p_improve_best_constant" in g else "-"])
    return report.table(["algorithm", "runs (training seeds)", "IQM", "optimality gap", "P(better than reference)",
                         "P(better than best constant)"], rows)


def write(scores, path):
    Path(path).write_text(json.dumps(scores, indent=0))
    return path
