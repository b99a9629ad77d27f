"""Evaluate the offline track against the simulator's truth: every
candidate policy (the scripted ones, the behaviour policies, and each
offline learner) is run on the test patients (the first ``--n-test`` of
``TEST_SEEDS``, at the datasets' ``faster`` fidelity; episodes cached in
runs/offline/), and each dataset's off-policy estimates (FQE,
PDIS, WIS, DR) of the candidates' values are compared with those true
values: error, RMSE, and the rank correlation across candidates.  Writes
results/offline.json and results/offline.md.  Nothing here chooses
anything: the learners' hyper-parameters are fixed beforehand and OPE only
reports."""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import time
from pathlib import Path

import numpy as np

from agents.behaviour import BEHAVIOURS
from studies.report import header, write
from tissue_env import evaluation as bench
from tissue_env.cli import parse, parser
from tissue_env.offline import data
from tissue_env.offline.learners import LEARNERS

N_TEST = 100
METHODS = ("fqe", "pdis", "wis", "dr")
SCRIPTED = ("no-therapy", "best-constant", "threshold", "reference")


def _set_threads():
    from tissue_env.training import torch_threads

    torch_threads()   # one torch thread by default ($TISSUE_TORCH_THREADS): the other workers keep their cores


def factories(task, models):
    """{candidate name: (factory(config) -> agent, cache key)} of one task."""
    import agents
    from agents.behaviour import behaviour_policy
    from tissue_env.envs.catalog import best_constant
    from tissue_env.offline.grid import OnGrid

    tid = data.task_id(task)
    best = best_constant(tid)
    out = {
        "no-therapy": (lambda cfg: agents.NoTherapy(cfg), "no-therapy"),
        "best-constant": (lambda cfg: agents.ConstantDose(cfg, best_constant(tid)),
                          f"best-constant:{best}"),
        "threshold": (lambda cfg: agents.Threshold(cfg), "threshold"),
        "reference": (lambda cfg: agents.reference_policy(tid, cfg), "reference"),
        "best-constant@grid": (lambda cfg: OnGrid(agents.ConstantDose(cfg, best_constant(tid)),
                                                  cfg), f"best-constant@grid:{best}"),
        "reference@grid": (lambda cfg: OnGrid(agents.reference_policy(tid, cfg), cfg), "reference@grid"),
    }
    for b in BEHAVIOURS:
        out[f"behaviour:{b}"] = (lambda cfg, b=b: behaviour_policy(tid, b, cfg), f"behaviour:{b}")
    for b in BEHAVIOURS:
        for lr in LEARNERS:
            d = Path(models) / data.task_name(task) / f"{lr}-{b}"
            if not (d / "policy.pt").exists():
                continue
            sha = hashlib.sha256((d / "policy.pt").read_bytes()).hexdigest()[:16]

            def load(cfg, d=d):
                import gymnasium as gym

                import tissue_env.envs  # noqa: F401

                _set_threads()
                return agents.load_offline(d, env=gym.make(tid))
            out[f"{lr}-{b}"] = (load, sha)
            if lr == "td3bc":
                out[f"{lr}-{b}@grid"] = (lambda cfg, load=load: OnGrid(load(cfg), cfg), sha)
    return out


def truth(task, name, factory, key, seeds, runs, workers):
    """The candidate's episodes on ``seeds`` (cached under ``runs``, keyed by ``key`` and the seeds)."""
    path = Path(runs) / data.task_name(task) / f"{name.replace(':', '_').replace('@', '_at_')}.json"
    want = {"key": key, "seeds": [int(s) for s in seeds], "fidelity": data.FIDELITY}
    if path.exists():
        old = json.loads(path.read_text())
        if all(old.get(k) == v for k, v in want.items()):
            return old["records"]
    t = time.perf_counter()
    rec = bench.evaluate(factory, data.task_id(task), seeds, overrides={"fidelity": data.FIDELITY},
                         workers=workers)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(dict(want, name=name, seconds=round(time.perf_counter() - t, 1), records=rec)) + "\n")
    return rec


def spearman(x, y):
    """Rank correlation of estimates ``x`` with truths ``y`` over every candidate; an estimate that is not
    defined (WIS when no logged trajectory follows the candidate) ranks last (tied), as a user who cannot score
    a policy would not pick it."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x)
    if ok.sum() == 0 or len(x) < 3:
        return math.nan
    x = np.where(ok, x, x[ok].min() - 1.0)
    if np.ptp(x) == 0:
        return math.nan
    return float(spearmanr(x, y).statistic)


def ope_candidates(b):
    return ["no-therapy", "best-constant@grid", "threshold", "reference@grid", "behaviour:reference-low",
            "behaviour:reference-high", "behaviour:random"] + [f"{lr}-{b}" for lr in ("bc", "cql", "iql")] + \
        [f"td3bc-{b}@grid"]


def run_ope(job):
    """OPE of one dataset's candidates (in a worker: the factories are rebuilt here)."""
    import gymnasium as gym

    import tissue_env.envs  # noqa: F401
    from agents.behaviour import behaviour_policy
    from tissue_env.offline import ope
    from tissue_env.offline.grid import DoseGrid

    task, b, root, models, fqe_steps, manifest = job
    facs = factories(task, models)
    _set_threads()
    env = gym.make(data.task_id(task), fidelity=data.FIDELITY)
    cfg = env.unwrapped.config
    grid = DoseGrid(cfg)
    eps = ope.episodes(data.load(task, b, root, manifest=manifest))
    names = [n for n in ope_candidates(b) if n in facs]
    cands = {n: facs[n][0](cfg) for n in names}
    t = time.perf_counter()
    est, info = ope.estimate(eps, cands, grid, fqe_steps=fqe_steps,
                             behaviour=behaviour_policy(data.task_id(task), b, cfg))
    info["seconds_total"] = round(time.perf_counter() - t, 1)
    info["episodes"] = len(eps)
    info["data_return"] = float(np.mean([e["reward"].sum() for e in eps]))
    info["keys"] = {n: facs[n][1] for n in names}
    return b, est, info


def fmt(iv):
    return f"{iv.mean:.2f} [{iv.lo:.2f}, {iv.hi:.2f}]"


def parse_args(argv=None):
    ap = parser(__doc__, workers=True, runs="runs/offline")
    ap.add_argument("--root", default="data/offline")
    ap.add_argument("--models", default="models/offline")
    ap.add_argument("--manifest", default="results/offline_manifest.json",
                    help="the datasets' checksums (default: results/offline_manifest.json)")
    ap.add_argument("--tasks", nargs="+", default=list(data.TASKS), choices=list(data.TASKS))
    ap.add_argument("--n-test", type=int, default=N_TEST)
    ap.add_argument("--fqe-steps", type=int, default=8000)
    ap.add_argument("--skip-ope", action="store_true", help="only the online truth (and the learner tables)")
    return parse(ap, "-m studies.offline.evaluate", argv)


def main(argv=None):
    run_study(parse_args(argv))


def run_study(args):
    out = Path(args.out)
    runs = Path(args.runs)
    seeds = list(bench.TEST_SEEDS[: args.n_test])
    old = json.loads((out / "offline.json").read_text()) if (out / "offline.json").exists() else {}
    report = {"schema": "tissue_env.offline_report/1", "command": args.command, "n_test": len(seeds),
              "fidelity": data.FIDELITY, "tasks": old.get("tasks", {})}
    for task in args.tasks:
        t0 = time.perf_counter()
        facs = factories(task, args.models)
        recs = {}
        for name, (fac, key) in facs.items():
            recs[name] = truth(task, name, fac, key, seeds, runs, args.workers)
            print(f"{task} {name}: {bench.returns(recs[name]).mean():.2f}", flush=True)
        R = {n: bench.returns(r) for n, r in recs.items()}
        iv = {n: bench.t_interval(v) for n, v in R.items()}
        tr = {"truth": {n: {"mean": v.mean, "lo": v.lo, "hi": v.hi, "outcomes": bench.outcomes(recs[n])}
                        for n, v in iv.items()}, "learners": {}, "ope": {}}
        for b in BEHAVIOURS:
            for lr in LEARNERS:
                n = f"{lr}-{b}"
                if n not in recs:
                    continue
                vb = bench.paired(recs[n], recs[f"behaviour:{b}"])
                vc = bench.paired(recs[n], recs["best-constant"])
                vr = bench.paired(recs[n], recs["reference"])
                tr["learners"][n] = {"learner": lr, "behaviour": b, "return": iv[n].__dict__,
                                     "minus_behaviour": vb.__dict__, "minus_constant": vc.__dict__,
                                     "minus_reference": vr.__dict__, "beats_behaviour": vb.lo > 0,
                                     "beats_constant": vc.lo > 0}
        if not args.skip_ope:

            prev = report["tasks"].get(data.task_name(task), {}).get("ope", {})
            jobs, kept = [], []
            for b in BEHAVIOURS:
                if not all(f"{lr}-{b}" in facs for lr in LEARNERS):
                    continue
                keys = {n: facs[n][1] for n in ope_candidates(b) if n in facs}
                o = prev.get(b)
                if o and o["info"].get("steps") == args.fqe_steps and set(o["estimates"]) == set(keys) and \
                        o["info"].get("keys", keys) == keys:
                    kept.append((b, o["estimates"], dict(o["info"], keys=keys)))   # the same candidates: kept
                else:
                    jobs.append((task, b, args.root, args.models, args.fqe_steps, args.manifest))
            if args.workers <= 1:
                done = map(run_ope, jobs)
            else:
                from tissue_env._workers import fork_pool

                pool = fork_pool(args.workers)
                done = pool.imap(run_ope, jobs)
            for b, est, info in itertools.chain(kept, done):
                names = list(est)
                true = np.array([iv[n].mean for n in names])
                rows = {}
                for m in METHODS:
                    e = np.array([est[n][m] for n in names])
                    ok = np.isfinite(e)
                    err = e - true
                    pick = names[int(np.nanargmax(np.where(ok, e, -np.inf)))] if ok.any() else None
                    rows[m] = {"spearman": spearman(e, true), "rmse": float(np.sqrt(np.nanmean(err[ok] ** 2)))
                               if ok.any() else math.nan, "bias": float(np.nanmean(err[ok])) if ok.any() else math.nan,
                               "defined": int(ok.sum()), "pick": pick,
                               "regret": float(true.max() - iv[pick].mean) if pick else math.nan}
                tr["ope"][b] = {"estimates": est, "truth": dict(zip(names, true.tolist())), "methods": rows,
                                "info": info}
                print(f"{task} OPE on {b}: " + ", ".join(f"{m} rho {rows[m]['spearman']:.2f} rmse "
                                                          f"{rows[m]['rmse']:.1f}" for m in METHODS), flush=True)
            if args.workers > 1:
                pool.close()
                pool.join()
        tr["seconds"] = round(time.perf_counter() - t0, 1)
        report["tasks"][data.task_name(task)] = tr
        (out / "offline.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    if plot(report, out / "offline_ope.png"):
        print(f"wrote {out / 'offline_ope.png'}")
    write(out / "offline.md", render(report))


def plot(rep, path):
    """Estimate against truth, per task (columns) and OPE method (colours), every dataset's candidates."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    tasks = [t for t, tr in rep["tasks"].items() if tr.get("ope")]
    if not tasks:
        return False
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 4.0), squeeze=False)
    for ax, t in zip(axes[0], tasks):
        lo, hi = np.inf, -np.inf
        for m, mk in zip(METHODS, "osD^"):
            x, y = [], []
            for o in rep["tasks"][t]["ope"].values():
                for n, v in o["truth"].items():
                    e = o["estimates"][n][m]
                    if np.isfinite(e):
                        x.append(v)
                        y.append(e)
            ax.scatter(x, y, s=14, marker=mk, alpha=0.6, label=m)
            if x:
                lo, hi = min(lo, min(x), min(y)), max(hi, max(x), max(y))
        if np.isfinite(lo):
            ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_title(t)
        ax.set_xlabel("true return (simulator, test patients)")
        ax.set_ylabel("off-policy estimate (training patients' data)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _num(x, d=1):
    """A number for a table: fixed point, or scientific where importance weights made it huge."""
    if x is None or not np.isfinite(x):
        return "nan"
    return f"{x:.{d}e}" if abs(x) >= 1e5 else f"{x:.{d}f}"


def _iv(d):
    return f"{d['mean']:.2f} [{d['lo']:.2f}, {d['hi']:.2f}]"


def render(rep):
    L = header("The offline track: offline learners and off-policy evaluation against the simulator's truth",
               rep["command"], "After `python -m studies.offline.datasets` and "
               "`python -m studies.offline.train`.")
    L += [f"Truth: each policy run on the first {rep['n_test']} test patients (`TEST_SEEDS`) at the datasets' "
         f"`{rep['fidelity']}` fidelity; mean return with its 95 % t interval; paired differences on the same "
         f"patients.  Datasets: 1,000 episodes each on training patients (results/offline_manifest.json).", ""]
    targets = {"beats_behaviour": [], "ope": {}}
    for task, tr in rep["tasks"].items():
        T = tr["truth"]
        L += [f"## {task}", "", "| policy | true return | outcomes |", "|---|---|---|"]
        for n in ("no-therapy", "best-constant", "reference", "reference@grid", "threshold") + \
                tuple(f"behaviour:{b}" for b in BEHAVIOURS):
            if n in T:
                L.append(f"| {n} | {_iv(T[n])} | {T[n]['outcomes']} |")
        L += ["", "| learner | data | true return | minus behaviour | minus best constant | minus reference |",
              "|---|---|---|---|---|---|"]
        wins = []
        for n, r in tr["learners"].items():
            star = " **" if r["beats_behaviour"] else ""
            L.append(f"| {r['learner']} | {r['behaviour']} | {_iv(r['return'])} | {_iv(r['minus_behaviour'])}"
                     f"{star} | {_iv(r['minus_constant'])} | {_iv(r['minus_reference'])} |")
            if r["beats_behaviour"]:
                wins.append(n)
        if wins:
            targets["beats_behaviour"].append(task)
        L += ["", f"Beat the behaviour that made their data (paired interval above 0, marked **): "
                  f"{', '.join(wins) if wins else 'none'}.", ""]
        if tr["ope"]:
            L += ["| data | method | rank corr. (Spearman) | RMSE | bias | defined | OPE's pick | its regret |",
                  "|---|---|---|---|---|---|---|---|"]
            agg = {m: [] for m in METHODS}
            for b, o in tr["ope"].items():
                for m in METHODS:
                    r = o["methods"][m]
                    agg[m].append((r["spearman"], r["rmse"]))
                    L.append(f"| {b} | {m} | {r['spearman']:.2f} | {_num(r['rmse'])} | {_num(r['bias'])} | "
                             f"{r['defined']}/{len(o['truth'])} | {r['pick']} | {r['regret']:.1f} |")
            score = {m: (np.nanmean([s for s, _ in v]) if any(np.isfinite(s) for s, _ in v) else -np.inf,
                         np.nanmean([e for _, e in v])) for m, v in agg.items()}
            best = max(METHODS, key=lambda m: (score[m][0], -score[m][1]))
            targets["ope"][task] = (best, score[best])
            L += ["", f"Best-ranking OPE method on {task}: **{best}** (mean rank correlation "
                      f"{score[best][0]:.2f} over the datasets, mean RMSE {_num(score[best][1])}).", ""]
            L += ["Estimates against the truth (per dataset; candidates' true returns in the first row):", ""]
            for b, o in tr["ope"].items():
                names = list(o["truth"])
                L += [f"<details><summary>{b}: {o['info']['episodes']} episodes, data return "
                      f"{o['info']['data_return']:.2f}</summary>", "",
                      "| candidate | truth | " + " | ".join(METHODS) + " | IS matched / ESS | coverage |",
                      "|---|---|" + "---|" * len(METHODS) + "---|---|"]
                for n in names:
                    e = o["estimates"][n]
                    L.append(f"| {n} | {o['truth'][n]:.2f} | " + " | ".join(_num(e[m], 2) for m in METHODS) +
                             f" | {e['matched']} / {e['ess']:.1f} | {e.get('coverage', math.nan):.2f} |")
                L += ["", "</details>", ""]
    L += ["![estimate against truth](offline_ope.png)", "", "## Targets", "",
          f"- An offline learner beats the behaviour that generated its data on {len(targets['beats_behaviour'])} of "
          f"{len(rep['tasks'])} tasks ({', '.join(targets['beats_behaviour']) or 'none'}; target: >= 2 of 4).",
          "- Best-ranking OPE method per task: " + "; ".join(
              f"{t}: {m} (rank corr. {s[0]:.2f}, RMSE {_num(s[1])})" for t, (m, s) in targets["ope"].items()) + ".",
          ""]
    return L


if __name__ == "__main__":
    main()
