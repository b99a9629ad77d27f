"""The reference policy set for each lesion size: its main options chosen at the
size on training patients, then checked on validation patients beside the
reference transferred from 100 cells and the best constant dose.

    python -m studies.tasks.size_reference [--tasks hidden] [--sizes 400,1600] [--choose 20] [--n 20]
        [--constants] [--top 5] [--test 0] [--workers 1]

Choice: per (task, size) every setting of :data:`GRIDS` (options of the task's
reference agent, ``agents.reference_policy``; the first setting is the
default, the one set at 100 cells) is scored on the first ``--choose``
training patients (``SPLITS["train"]``) at the reference fidelity; the setting
with the best mean return is chosen (a tie goes to the earlier one).  Check:
the chosen setting, the transferred default and the best constant dose
(``tissue_env.envs.catalog.best_constant``, set at 100 cells) on the first
``--n`` validation patients, paired seed by seed: chosen - transferred, and
chosen - best constant (does the task discriminate at that size once its
reference is set for it?).  The choice uses no test patient.  One sweep run per
(task, size, split, setting) in ``runs/size_reference/`` (``--runs``),
resumable.  Writes ``<out>/size_reference.md`` and ``.json`` (``size_reference_n<sizes>``
when ``--sizes`` is not the default).

``--constants``: the best constant dose set for the size as well, by the
protocol's rule (``studies.tasks.discrimination``): the constant grid (11
levels for one therapy, 6 per therapy otherwise) on the ``--choose`` training
patients, its ``--top`` best on the ``--n`` validation patients, the best mean
there chosen; the check then pairs the chosen reference with it too.
``--shortlist K`` (with ``--constants``): at a size with a smaller registered
one (1,600 after 400), a grid of more than K points is cut to the K best of the
smaller size's grid on the same training patients (run first, or read back),
so that collateral's 216-dose grid costs 32 runs at 1,600 cells, not 216; a
coarse-to-fine choice, reported in the page's header.
``--test N``: once the choices are made, the chosen reference, the transferred
one, the size's constant (with ``--constants``) and the transferred constant on
the first N test patients, paired: the task card at that size.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from studies.tasks.sizes import tasks_and_sizes
from tissue_env import cli
from tissue_env.envs import size_id
from tissue_env.envs.catalog import best_constant
from tissue_env.evaluation import SPLITS, outcomes, paired, returns, t_interval
from tissue_env.sweep import Run, backend_kwargs, run_sweep

SCRIPT = "-m studies.tasks.size_reference"
SIZES = (400, 1600)
# per task: the reference's options tried at a size, the default (the 100-cell setting) first
GRIDS = {
    "resistance": ({}, {"stop_at": 1.0, "restart_at": 1.2}, {"stop_at": 1.2, "restart_at": 1.4}),
    "toxicity": ({}, {"margin": 0.8}, {"margin": 0.95}),
    "collateral": ({}, {"margin": 0.1}, {"protect": 0.9}, {"margin": 0.1, "protect": 0.9}),
    "hidden": ({}, {"cut": 0.03}, {"cut": 0.09}, {"margin": 0.3}, {"margin": 0.3, "cut": 0.03},
               {"margin": 0.3, "cut": 0.09}, {"predictor": "full"}, {"predictor": "full", "cut": 0.03},
               {"predictor": "full", "cut": 0.09},
               # the reading from the second biopsy with mutant cells on (PhenotypeInference's skip): the one
               # taken at reset comes before an a0 mutant has shrunk; in the next one the gaps of the first 20
               # training patients are at most -0.09 (a0) and at least 0.00 (p0) at 100, 400 and 1,600 cells
               # (python -m studies.tasks.biopsy_gaps, results/biopsy_gaps.md)
               {"skip": 1, "cut": -0.05}, {"skip": 1, "cut": -0.05, "margin": 0.3}, {"skip": 1, "cut": -0.02},
               {"skip": 1, "cut": -0.02, "margin": 0.3}),
}


def tag(setting):
    """A setting as a run-key fragment (``default`` for the 100-cell one)."""
    return "_".join(f"{k}{v}" for k, v in sorted(setting.items())) or "default"


def dose_tag(doses):
    """A constant dose vector as a run-key fragment."""
    return "constant" + "_".join(f"{x:g}" for x in doses)


def _grid(task):
    from studies.tasks.discrimination import levels_for
    from tissue_env.evaluation import constant_grid

    k = len(best_constant(task))
    return [[round(x, 6) for x in d] for d in constant_grid(k, levels_for(k))]


def _grid_runs(args, task, n, grid):
    seeds = list(SPLITS["train"][: args.choose])
    return [Run(f"{task}-n{n}-train{args.choose}-{dose_tag(d)}", {"task": task, "n0": n, "seeds": seeds,
                                                                  "doses": d}) for d in grid]


def shortlist_source(args, task, n):
    """The smaller registered size whose grid ranking cuts ``task``'s grid at ``n`` (``--shortlist``), or None.

    :param args: the parsed command line.
    :param task: the task name.
    :param n: the size.
    :returns: the smaller size, or None when the grid is run whole there.
    """
    if not args.shortlist or len(_grid(task)) <= args.shortlist or n not in SIZES or SIZES.index(n) == 0:
        return None
    return SIZES[SIZES.index(n) - 1]


def source_runs(args):
    """The whole grid at each shortlist's source size (the runs :func:`constant_runs` ranks; ``[]`` without
    ``--shortlist``)."""
    out = {}
    for t in args.tasks:
        for n in args.sizes:
            m = shortlist_source(args, t, n)
            if m is not None:
                out.update({r.key: r for r in _grid_runs(args, t, m, _grid(t))})
    return list(out.values())


def _ranked(runs, res):
    """``[(mean return, doses)]`` of finished grid runs, best first (a tie goes to the earlier grid point)."""
    got = []
    for r in runs:
        one = res[r.key]
        if not one["ok"]:
            raise RuntimeError(f"run {r.key} failed: {one.get('error')}; rerun the study to retry it")
        got.append((float(np.mean(returns(one["result"]["records"]))), r.config["doses"]))
    return sorted(got, key=lambda x: -x[0])


def constant_runs(args, res=None):
    """The runs that choose the size's constant: the protocol's grid on the training patients.

    :param args: the parsed command line.
    :param res: the finished runs by key (:func:`tissue_env.sweep.run_sweep`); needed only where
        ``--shortlist`` cuts a grid (the source size's runs must be among them).
    :returns: the list of :class:`tissue_env.sweep.Run`.
    """
    out = []
    for t in args.tasks:
        for n in args.sizes:
            grid, m = _grid(t), shortlist_source(args, t, n)
            if m is not None:
                if res is None:
                    raise ValueError(f"the grid of {t} at {n} cells is cut by the one at {m}: pass its results")
                grid = [d for _, d in _ranked(_grid_runs(args, t, m, grid), res)[: args.shortlist]]
            out += _grid_runs(args, t, n, grid)
    return out


def top_constants(args, res):
    """The ``--top`` constants of each (task, size) by mean return on the training patients.

    :param args: the parsed command line.
    :param res: the finished runs by key.
    :returns: ``{(task, n0): [doses, ...]}``, best first (a tie goes to the earlier grid point).
    """
    out = {}
    for t in args.tasks:
        for n in args.sizes:
            runs = [r for r in constant_runs(args, res) if r.config["task"] == t and r.config["n0"] == n]
            out[(t, n)] = [d for _, d in _ranked(runs, res)[: args.top]]
    return out


def episodes(config, seed):
    """One sweep run: one policy on one task at one size, every patient -> ``{"records", "seconds"}``.

    :param config: ``{"task", "n0", "seeds"}`` and ``"setting"`` (the reference's options) or ``"doses"``.
    :param seed: unused (the patients are ``config["seeds"]``).
    :returns: the records and the wall time per episode.
    """
    from agents import ConstantDose, reference_policy
    from tissue_env.evaluation import evaluate

    sid = size_id(config["task"], config["n0"])
    if "doses" in config:
        fac = lambda cfg: ConstantDose(cfg, config["doses"])   # noqa: E731
    else:
        fac = lambda cfg: reference_policy(sid, cfg, **config["setting"])   # noqa: E731
    c0 = time.perf_counter()
    recs = evaluate(fac, sid, config["seeds"])
    return {"records": recs, "seconds": (time.perf_counter() - c0) / len(recs)}


def choice_runs(args):
    """The runs that choose: every setting of the grid on the training patients, per task and size."""
    seeds = list(SPLITS["train"][: args.choose])
    return [Run(f"{t}-n{n}-train{args.choose}-{tag(s)}", {"task": t, "n0": n, "seeds": seeds, "setting": s})
            for t in args.tasks for n in args.sizes for s in GRIDS[t]]


def chosen(args, res):
    """The setting chosen per (task, size): the best mean return on the training patients.

    :returns: ``{(task, n0): (setting, {tag: mean return})}``.
    """
    out = {}
    for t in args.tasks:
        for n in args.sizes:
            means = {}
            for s in GRIDS[t]:
                got = res[f"{t}-n{n}-train{args.choose}-{tag(s)}"]
                if not got["ok"]:
                    raise RuntimeError(f"run {got['key']} failed: {got.get('error')}; rerun the study to retry it")
                means[tag(s)] = float(np.mean(returns(got["result"]["records"])))
            best = max(GRIDS[t], key=lambda s: (means[tag(s)], -GRIDS[t].index(s)))
            out[(t, n)] = (best, means)
    return out


def policy_runs(picks, tops, split, n):
    """The runs of the chosen and transferred reference and of the constants on ``n`` patients of ``split``.

    :param picks: :func:`chosen`'s result.
    :param tops: ``{(task, n0): [doses]}``: the constants set for the size to run too (none: ``{}``).
    :param split: ``"valid"`` or ``"test"``.
    :param n: the first ``n`` patients of the split.
    :returns: the list of :class:`tissue_env.sweep.Run` (no key twice).
    """
    seeds = list(SPLITS[split][:n])
    out = {}
    for (t, n0), (best, _) in picks.items():
        base = {"task": t, "n0": n0, "seeds": seeds}
        for setting in ({}, best):
            key = f"{t}-n{n0}-{split}{n}-{tag(setting)}"
            out[key] = Run(key, {**base, "setting": setting})
        for doses in [[round(float(x), 6) for x in best_constant(t)]] + tops.get((t, n0), []):
            key = f"{t}-n{n0}-{split}{n}-{dose_tag(doses)}"
            out[key] = Run(key, {**base, "doses": doses})
    return list(out.values())


def check_runs(args, picks, tops=None):
    """The runs that check: chosen, transferred and best constant (and the size's top constants) on the
    validation patients."""
    return policy_runs(picks, tops or {}, "valid", args.n)


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, runs="runs/size_reference")
    ap.set_defaults(workers=1)
    ap.add_argument("--tasks", default="hidden", help="comma-separated task names")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated n0 (registered sizes)")
    ap.add_argument("--choose", type=int, default=20, help="training patients the setting is chosen on")
    ap.add_argument("--n", type=int, default=20, help="validation patients the choice is checked on")
    ap.add_argument("--constants", action="store_true", help="also set the best constant dose for each size")
    ap.add_argument("--top", type=int, default=5, help="with --constants: the grid's best re-run on validation")
    ap.add_argument("--shortlist", type=int, default=0,
                    help="with --constants: cut a grid of more than K points at 1600 to the K best at 400 (0: not)")
    ap.add_argument("--test", type=int, default=0, help="then the choices on the first N test patients (0: not)")
    args = cli.parse(ap, SCRIPT, argv)
    args.backend, args.address, args.cpus_per_run = "local", None, 1
    tasks_and_sizes(ap, args, SIZES)
    for name, n, split in (("--choose", args.choose, "train"), ("--n", args.n, "valid")):
        if not 1 <= n <= len(SPLITS[split]):
            ap.error(f"{name} = {n} is invalid; allowed: 1..{len(SPLITS[split])} ({split} patients)")
    if not 0 <= args.test <= len(SPLITS["test"]):
        ap.error(f"--test = {args.test} is invalid; allowed: 0..{len(SPLITS['test'])} (test patients)")
    if args.top < 1:
        ap.error(f"--top = {args.top} is invalid; allowed: an integer >= 1")
    if args.shortlist < 0 or (args.shortlist and args.shortlist < args.top):
        ap.error(f"--shortlist = {args.shortlist} is invalid; allowed: 0 (the whole grid) or an integer >= --top "
                 f"({args.top})")
    if args.workers < 1:
        ap.error(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    return args


def _frag(config):
    """A policy run's key fragment: the reference setting's tag or the constant's."""
    return tag(config["setting"]) if "setting" in config else dose_tag(config["doses"])


def _records(todo, res):
    """``{(task, n0): {fragment: records}}`` of finished policy runs; a failed run is an error (named)."""
    out = {}
    for r in todo:
        got = res.get(r.key)
        if got is None or not got["ok"]:
            raise RuntimeError(f"run {r.key} failed: {None if got is None else got.get('error')}; rerun the study "
                               f"to retry it")
        out.setdefault((r.config["task"], r.config["n0"]), {})[_frag(r.config)] = got["result"]["records"]
    return out


def _mean(recs):
    return float(np.mean(returns(recs)))


def _flag(d):
    return str(d) + (" **discriminates**" if d.lo > 0 else "")


def card_rows(args, picks, size_const, sweep):
    """The task card at each size on the first ``--test`` test patients (the choices already made).

    :returns: ``(rows, {(task, n0): {name: records}})``.
    """
    todo = policy_runs(picks, {k: [v] for k, v in size_const.items()}, "test", args.test)
    got = _records(todo, run_sweep(todo, episodes, Path(args.runs), desc="test", **sweep))
    rows, dump = [], {}
    for (t, n), (best, _) in picks.items():
        by = got[(t, n)]
        moved_c = by[dose_tag([round(float(x), 6) for x in best_constant(t)])]
        rec = {"chosen": by[tag(best)], "transferred": by[tag({})], "best_constant": moved_c}
        row = [t, n, str(t_interval(returns(rec["chosen"]))), str(t_interval(returns(rec["transferred"]))),
               str(t_interval(returns(moved_c)))]
        if (t, n) in size_const:
            rec["size_constant"] = by[dose_tag(size_const[(t, n)])]
            row += [str(t_interval(returns(rec["size_constant"]))), _flag(paired(rec["chosen"], rec["size_constant"]))]
        else:
            row += ["-", "-"]
        row += [_flag(paired(rec["chosen"], moved_c)), str(paired(rec["chosen"], rec["transferred"])),
                outcomes(rec["chosen"])]
        rows.append(row)
        dump[(t, n)] = rec
    return rows, dump


def run_study(args):
    c0 = time.time()
    sweep = dict(workers=args.workers, **backend_kwargs(args))
    choose, src = choice_runs(args), {}
    if args.constants:   # the shortlists' source grids first (none without --shortlist), then the cut grids
        src = run_sweep(source_runs(args), episodes, Path(args.runs), desc="grid", **sweep)
        choose += constant_runs(args, src)
    res = {**src, **run_sweep(choose, episodes, Path(args.runs), desc="choice", **sweep)}
    picks = chosen(args, res)
    tops = top_constants(args, res) if args.constants else {}
    todo = check_runs(args, picks, tops)
    valid = _records(todo, run_sweep(todo, episodes, Path(args.runs), desc="check", **sweep))
    size_const = {key: max(ds, key=lambda d: (_mean(valid[key][dose_tag(d)]), -ds.index(d)))
                  for key, ds in tops.items()}
    rows, dump = [], {}
    for (t, n), (best, means) in picks.items():
        by = valid[(t, n)]
        const = by[dose_tag([round(float(x), 6) for x in best_constant(t)])]
        moved, own = by[tag({})], by[tag(best)]
        row = [t, n, tag(best), ", ".join(f"{k} {v:.1f}" for k, v in means.items()),
               str(t_interval(returns(own))), str(t_interval(returns(moved))), str(t_interval(returns(const))),
               str(paired(own, moved)), _flag(paired(own, const)), outcomes(own)]
        entry = {"chosen": best, "train_means": means,
                 "valid": {"chosen": own, "transferred": moved, "best_constant": const}}
        if (t, n) in size_const:
            sc = by[dose_tag(size_const[(t, n)])]
            row += [str(tuple(size_const[(t, n)])), str(t_interval(returns(sc))), _flag(paired(own, sc))]
            entry["size_constant"] = size_const[(t, n)]
            entry["top_constants"] = tops[(t, n)]
            entry["valid"]["size_constant"] = sc
        rows.append(row)
        dump[f"{t}-n{n}"] = entry
    head = ["task", "n0", "chosen", "training means per setting", "chosen (valid)", "transferred (valid)",
            "best constant (valid)", "chosen - transferred", "chosen - best constant", "outcomes (chosen)"]
    if args.constants:
        head += ["constant set for the size", "its return (valid)", "chosen - size constant"]
    lines = report.header(
        "The reference policy set for each lesion size", args.command,
        f"Choice: every setting of the task's grid (studies.tasks.size_reference.GRIDS; 'default' = the setting "
        f"set at 100 cells) on the first {args.choose} training patients at the size; the best mean return "
        f"chosen. Check: on the first {args.n} validation patients (the same seeds in every column), reference "
        f"fidelity. 'best constant' = the one set at 100 cells"
        + (f"; 'size constant' = the protocol's constant grid on the same training patients, its {args.top} best "
           f"on the validation patients, the best there" if args.constants else "")
        + (f" (a grid of more than {args.shortlist} points is cut at 1,600 cells to its {args.shortlist} best at "
           f"400 on the same training patients)" if args.constants and args.shortlist else "")
        + f". Returns: mean [95 % t interval]; differences paired seed by seed. The choices use no test patient. "
        f"This call {time.time() - c0:.0f} s.")
    lines += report.table(head, rows)
    if args.test:
        trows, tdump = card_rows(args, picks, size_const, sweep)
        for (t, n), rec in tdump.items():
            dump[f"{t}-n{n}"]["test"] = rec
        lines += ["", f"The task card at each size on the first {args.test} test patients, once the choices were "
                      f"made (all times: this call {time.time() - c0:.0f} s).", ""]
        lines += report.table(["task", "n0", "chosen reference", "transferred reference", "best constant (100)",
                               "size constant", "chosen - size constant", "chosen - best constant (100)",
                               "chosen - transferred", "outcomes (chosen)"], trows)
    out = Path(args.out)
    name = "size_reference" + ("" if args.sizes == list(SIZES) else "_n" + "_".join(map(str, args.sizes)))
    report.write(out / f"{name}.md", lines, echo=True)
    from tissue_env._files import write_json

    write_json(out / f"{name}.json", {"command": args.command, "tasks": dump})
    return dump


def main(argv=None):
    return run_study(parse_args(argv))


if __name__ == "__main__":
    main()
