"""Agents trained at a lesion size, against the ones trained at 100 cells and
transferred: does training at the size beat moving a policy across sizes?

    python -m studies.tasks.size_training [--tasks toxicity] [--n0 400] [--algo PPO-norm] [--seeds 0,1,2]
        [--test 20] [--workers 2] [--models models/sizes] [--state runs/size_training] [--out results]

Training: the zoo's run (``tissue_env.training.zoo.train_one``: the
protocol's training patients, training fidelity, validation curve on the first
30 validation patients at the size, checkpoint chosen there) for ``--algo`` at
its stated budget (``zoo.BUDGET``), on the size's id
(``tissue_env.envs.size_id``); models in ``<models>/<task>/<algo>-n<n0>_s<seed>/``
(apart from the zoo's: the leaderboard's rows are agents trained at 100).
Test: the first ``--test`` test patients at the size, reference fidelity: the
size-trained agents (mean over seeds, patient by patient), the same family
trained at 100 cells at the same budget (``models/zoo/<task>/<algo>_s*``) and
the protocol's long runs (``<family>-long``), both transferred, paired with each
other and with the reference and the constant set for the size
(``results/size_reference_n<n0>.json``: their records on the same test
patients).  Nothing is chosen on test patients.  Writes
``<out>/size_training_n<n0>.md`` and ``.json``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from studies import report
from studies.tasks.sizes import parse_seeds, parse_tasks
from tissue_env import cli
from tissue_env.envs import TASK_SIZES, size_id
from tissue_env.evaluation import SPLITS, outcomes, paired, returns, t_interval
from tissue_env.sweep import Run, run_sweep

SCRIPT = "-m studies.tasks.size_training"


def train_runs(args):
    """The sweep's training runs: one per (task, seed) at ``--n0``.

    :param args: the parsed command line.
    :returns: the list of :class:`tissue_env.sweep.Run`.
    """
    from tissue_env.training.zoo import BUDGET

    return [Run(f"{t}-{args.algo}-n{args.n0}-s{s}", {"task": t, "algo": args.algo, "label": f"{args.algo}-n{args.n0}",
                                                      "n0": args.n0, "timesteps": BUDGET[args.algo],
                                                      "curve_split": "valid", "out": str(args.models),
                                                      "state": str(args.state)}, s)
            for s in args.seeds for t in args.tasks]


def parse_args(argv=None):
    from tissue_env.training.zoo import BUDGET

    ap = cli.parser(__doc__, workers=True, out="results")
    ap.add_argument("--tasks", default="toxicity", help="comma-separated task names")
    ap.add_argument("--n0", type=int, default=400, help="the lesion size trained at")
    ap.add_argument("--algo", default="PPO-norm", help="a zoo algorithm (its stated budget)")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    ap.add_argument("--test", type=int, default=20, help="test patients scored (the first N)")
    ap.add_argument("--models", default="models/sizes", help="the size-trained models' folder")
    ap.add_argument("--zoo", default="models/zoo", help="the models trained at 100 cells")
    ap.add_argument("--state", default="runs/size_training", help="the unfinished runs' folder")
    args = cli.parse(ap, SCRIPT, argv)
    args.tasks = parse_tasks(ap, args.tasks)
    args.seeds = parse_seeds(ap, args.seeds)
    sizes = [n for n in TASK_SIZES if n != 100]
    if args.n0 not in sizes:
        ap.error(f"--n0 = {args.n0} is invalid; allowed: {sizes}")
    if args.algo not in BUDGET or args.algo == "SelfPlayPPO":
        ap.error(f"--algo = {args.algo!r} is invalid; allowed: {[a for a in BUDGET if a != 'SelfPlayPPO']}")
    if not 1 <= args.test <= len(SPLITS["test"]):
        ap.error(f"--test = {args.test} is invalid; allowed: 1..{len(SPLITS['test'])} (test patients)")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    args.models, args.state, args.zoo = Path(args.models), Path(args.state), Path(args.zoo)
    return args


def _score(models, sid, seeds, workers):
    """Every model's records at the size (its spaces are the size's: one per task), and their mean per patient."""
    from agents import load_sb3
    from studies.benchmark.leaderboard import algo_mean
    from tissue_env.evaluation import evaluate

    per = [evaluate(load_sb3(Path(m) / "final.zip", env=sid), sid, seeds, workers=workers) for m in models]
    return per, (algo_mean(per) if per else None)


def _card(n0, task, n):
    """The reference and the constant set for the size on the first ``n`` test patients
    (results/size_reference_n<n0>.json), or None where that card is missing or on other patients."""
    p = Path("results") / f"size_reference_n{n0}.json"
    try:
        got = json.loads(p.read_text())["tasks"][f"{task}-n{n0}"]["test"]
        ref, const = got["chosen"], got["size_constant"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    want = list(SPLITS["test"][:n])
    return (ref, const) if [r["seed"] for r in ref] == want == [r["seed"] for r in const] else None


def run_study(args):
    from studies.benchmark.leaderboard import models as zoo_models
    from tissue_env.training.zoo import LONG_SUFFIX, train_one

    c0 = time.time()
    todo = train_runs(args)
    res = run_sweep(todo, train_one, args.state / "records", workers=args.workers, desc="training",
                    match=("curve_split",))
    failed = [k for k, r in res.items() if not r["ok"]]
    if failed:
        raise RuntimeError(f"runs {failed} failed: {[res[k].get('error', '')[-200:] for k in failed]}; rerun to "
                           f"retry them")
    seeds = list(SPLITS["test"][: args.test])
    zoo = zoo_models(args.zoo)
    rows, dump = [], {}
    for t in args.tasks:
        sid = size_id(t, args.n0)
        mine = [res[r.key]["result"]["model"] for r in todo if r.config["task"] == t]
        moved = zoo.get(t, {}).get(args.algo, [])
        longs = [d for label, ds in sorted(zoo.get(t, {}).items()) if label.endswith(LONG_SUFFIX) for d in ds]
        got = {name: _score(ms, sid, seeds, args.workers) for name, ms in
               (("size-trained", mine), ("transferred", moved), ("transferred long", longs))}
        own = got["size-trained"][1]
        row = [t, args.n0, len(seeds), f"{t_interval(returns(own))} ({len(mine)} seeds)"]
        for name in ("transferred", "transferred long"):
            per, mean = got[name]
            row += ["-", "-"] if mean is None else [f"{t_interval(returns(mean))} ({len(per)} seeds)",
                                                    str(paired(own, mean))]
        card = _card(args.n0, t, args.test)
        if card is None:
            row += ["-", "-", "-", "-"]
        else:
            ref, const = card
            row += [str(t_interval(returns(ref))), str(paired(own, ref)), str(t_interval(returns(const))),
                    str(paired(own, const))]
        row.append(outcomes([r for per in got["size-trained"][0] for r in per]))
        rows.append(row)
        walls = [res[r.key]["result"]["wall_s"] / 60 for r in todo if r.config["task"] == t]
        dump[t] = {"size_trained": mine, "transferred": moved, "transferred_long": longs,
                   "records": {k: v[0] for k, v in got.items()}, "train_minutes": walls}
    lines = report.header(
        f"Agents trained at {args.n0} cells against agents trained at 100 and transferred", args.command,
        f"{args.algo} at its stated budget on the size's id, the zoo's protocol (training patients; checkpoint "
        f"chosen on 30 validation patients at the size); scored on the first {args.test} test patients at "
        f"{args.n0} cells, reference fidelity; rows are means over training seeds, patient by patient; "
        f"differences paired patient by patient ('size-trained - x'). 'Reference / constant set for the size': "
        f"results/size_reference_n{args.n0}.json on the same patients. Training wall time per seed: "
        + "; ".join(f"{t} {', '.join(f'{m:.1f}' for m in d['train_minutes'])} min" for t, d in dump.items())
        + f". This call {time.time() - c0:.0f} s.")
    lines += report.table(["task", "n0", "n", "size-trained", f"transferred {args.algo} (100)",
                           "size-trained - transferred", "transferred long runs (100)",
                           "size-trained - transferred long", "reference set for the size",
                           "size-trained - reference", "constant set for the size", "size-trained - constant",
                           "outcomes (size-trained)"], rows)
    name = f"size_training_n{args.n0}"
    report.write(Path(args.out) / f"{name}.md", lines, echo=True)
    from tissue_env._files import write_json

    write_json(Path(args.out) / f"{name}.json", {"command": args.command, "tasks": dump})
    return dump


def main(argv=None):
    return run_study(parse_args(argv))


if __name__ == "__main__":
    main()
