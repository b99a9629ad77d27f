"""Does each therapy task discriminate?  The best constant dose of a grid
against the task's reference policy (and an oracle), paired on common test
seeds; writes results/discrimination.md and
results/discrimination.json (a run of some tasks keeps the others' rows).

Protocol: the constant grid (>= 11 levels for one therapy, >= 6 per therapy
otherwise) is scored on ``--select`` TRAIN seeds; its ``--top`` best are
then run on ``--valid`` VALID seeds and the best of those on the validation
seeds is the constant reported, run once on the TEST seeds (nothing is
chosen on test patients; until the validation split, the choice among the
top 5 was made on the test seeds); the reference policy and the oracle run
on the same test seeds.  Paired difference =
reference - best constant, seed by seed, with its 95 % t interval.

    python -m studies.tasks.discrimination       # every task, 100 test seeds (about 15 min on 2 cores)
    python -m studies.tasks.discrimination --tasks toxicity --test 24 --select 8   # quick
    python -m studies.tasks.discrimination --render   # the .md again from the .json, no episode run

``--render`` is for a change of what the report prints beside the measurements (the task cards' text,
``TASK_CARDS``): the table comes from results/discrimination.json as measured, the Command line is the
one the rows were measured with, and a line says when and how the file was rendered.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from agents import ConstantDose, PhenotypeInference, ToxicityAware, reference_policy
from studies import report
from tissue_env import cli
from tissue_env.envs import env_id
from tissue_env.envs.catalog import BEST_CONSTANTS, THERAPY_TASKS, write_best_constants
from tissue_env.envs.tasks import TASK_CARDS
from tissue_env.envs.therapy_env import make_registered
from tissue_env.evaluation import (
    TEST_SEEDS,
    TRAIN_SEEDS,
    VALID_SEEDS,
    best_constants,
    constant_grid,
    evaluate,
    outcomes,
    paired,
    returns,
    t_interval,
)

TASKS = THERAPY_TASKS


class _ToxOracle(ToxicityAware):
    """ToxicityAware that reads the patient's sensitivity from the privileged observation."""

    def doses(self, obs):
        self.known_gain = float(obs[self.ix["tox_gain"]])
        if self._state is not None:
            self._state["g"] = self.known_gain
        return super().doses(obs)


def oracle(name):
    """(factory, overrides) of the task's oracle (it sees what the clinician cannot), or None."""
    if name == "hidden":
        return (lambda cfg: PhenotypeInference(cfg, oracle=True, predictor="full"),
                {"privileged": True, "observation": "vector", "biopsy": None})
    if name == "toxicity":
        return (lambda cfg: _ToxOracle(cfg), {"privileged": True})
    if name == "collateral":
        from agents import ResidentLossFeedback

        return (lambda cfg: ResidentLossFeedback(cfg, known_a0=True), {"privileged": True})
    return None


def extras(name):
    """Other policies worth a row of their own: {label: (factory, overrides)}."""
    if name == "hidden":   # does the no-growth-mixture predictor's choice of dose do better than full dose?
        return {"inference + full dose (no predictor)": (lambda cfg: PhenotypeInference(cfg, predictor="full"), None)}
    if name == "resistance":   # Zhang et al.'s own thresholds
        from agents import AdaptiveTherapy

        return {"Zhang thresholds (0.5 b0 / b0)": (lambda cfg: AdaptiveTherapy(cfg, stop_at=0.5, restart_at=1.0),
                                                   None),
                "PI hold of the sensitive fraction": (lambda cfg: AdaptiveTherapy(cfg, mode="hold"), None)}
    return {}


def levels_for(k):
    return 11 if k == 1 else 6


def measure(name, test, select, top=5, workers=2, valid=None):
    """One task's row and records (see the module note)."""
    task = env_id(name)
    k = len(make_registered(task).config.therapies)
    c0 = time.time()
    grid = constant_grid(k, levels_for(k))
    best_sel = best_constants(ConstantDose, task, grid, select, top=top, workers=workers)
    valid = list(VALID_SEEDS[:100]) if valid is None else valid
    cands = [(d, evaluate(lambda cfg, d=d: ConstantDose(cfg, list(d)), task, valid, workers=workers))
             for d, _ in best_sel]
    best_d, best_valid = max(cands, key=lambda x: returns(x[1]).mean())
    best = evaluate(lambda cfg: ConstantDose(cfg, list(best_d)), task, test, workers=workers)
    none = evaluate(lambda cfg: ConstantDose(cfg, [0.0] * k), task, test, workers=workers)
    ref = evaluate(lambda cfg: reference_policy(task, cfg), task, test, workers=workers)
    orc = oracle(name)
    orc_rec = evaluate(orc[0], task, test, overrides=orc[1], workers=workers) if orc else None
    extra = {}
    for label, (fac, over) in extras(name).items():
        rec = evaluate(fac, task, test, overrides=over, workers=workers)
        extra[label] = {"return": str(t_interval(returns(rec))), "minus_constant": str(paired(rec, best)),
                        "minus_reference": str(paired(rec, ref)), "outcomes": outcomes(rec)}
    d = paired(ref, best)
    row = {"task": task, "grid": f"{levels_for(k)}^{k}", "best_constant": list(best_d),
           "no_therapy": str(t_interval(returns(none))), "constant": str(t_interval(returns(best))),
           "reference": str(t_interval(returns(ref))), "oracle": str(t_interval(returns(orc_rec))) if orc else "-",
           "paired": str(d), "paired_mean": d.mean, "paired_lo": d.lo, "paired_hi": d.hi,
           "wins": bool(d.lo > 0), "ref_outcomes": outcomes(ref), "const_outcomes": outcomes(best),
           "n_test": len(test), "n_select": len(select), "n_valid": len(valid),
           "constant_valid": str(t_interval(returns(best_valid))), "extras": extra,
           "seconds": round(time.time() - c0)}
    return row, {"constant": best, "reference": ref, "oracle": orc_rec, "none": none}


def parse_args(argv=None):
    ap = cli.parser(__doc__, workers=True, out="results")
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--test", type=int, default=100, help="test seeds (the first N of TEST_SEEDS)")
    ap.add_argument("--select", type=int, default=24, help="train seeds to score the constant grid on")
    ap.add_argument("--top", type=int, default=5, help="best constants re-run on the validation seeds")
    ap.add_argument("--valid", type=int, default=100, help="validation seeds (the first N of VALID_SEEDS)")
    ap.add_argument("--render", action="store_true",
                    help="write discrimination.md again from discrimination.json (no episode run)")
    return cli.parse(ap, "-m studies.tasks.discrimination", argv)


def measured_command(saved, fallback):
    """The command the saved rows were measured with (one for all), else ``fallback``.

    :param saved: results/discrimination.json's content ({task: {"row": {..., "command": ...}, ...}})
    :param fallback: the command to name when the rows' commands differ or are missing
    :returns: the command line
    """
    got = {v["row"].get("command") for v in saved.values()}
    return got.pop() if len(got) == 1 and None not in got else fallback


# the package data the catalog reads, in this checkout
PACKAGE_CONSTANTS = Path(__file__).resolve().parents[2] / "tissue_env" / "envs" / BEST_CONSTANTS


def package_constants(saved):
    """The package data of :func:`tissue_env.envs.catalog.best_constant` from this study's rows.

    :param saved: results/discrimination.json's content (task -> {"row": ...}).
    :returns: ``{task: {"best_constant", "chosen_on", "command"}}``.
    """
    return {name: {"best_constant": [float(x) for x in e["row"]["best_constant"]],
                   "chosen_on": f"the grid on the first {e['row']['n_select']} TRAIN_SEEDS, its best 5 on the first "
                                f"{e['row']['n_valid']} VALID_SEEDS",
                   "command": e["row"]["command"]} for name, e in saved.items()}


def run_study(args):
    test = list(TEST_SEEDS[: args.test])
    sel = list(TRAIN_SEEDS[: args.select])
    out = Path(args.out)
    store = out / "discrimination.json"
    saved = json.loads(store.read_text()) if store.exists() else {}   # rows of tasks not re-run this time stay
    if args.render and not saved:
        raise SystemExit(f"--render: no {store} to render")
    command, rendered = args.command, []
    if args.render:
        command = measured_command(saved, args.command)
        rendered = [f"Rendered again from results/discrimination.json by `{args.command}` on {report.today()} "
                    "(the measurements are the rows' own; only the text beside them is today's)."]
    for name in report.progress([] if args.render else args.tasks.split(","), "tasks", unit="task"):
        row, rec = measure(name, test, sel, args.top, args.workers, list(VALID_SEEDS[: args.valid]))
        row["command"] = args.command
        saved[name] = {"row": row, **rec}
        report.say(json.dumps(row))
        store.parent.mkdir(parents=True, exist_ok=True)
        store.write_text(json.dumps(saved, default=lambda o: o.item() if isinstance(o, np.generic) else o))
        write_best_constants(package_constants(saved), PACKAGE_CONSTANTS)
    lines = report.header(
        "Do the therapy tasks discriminate?", command, *rendered,
        "Per task: the constant grid (11 levels for one therapy, 6 per therapy otherwise) scored on the first "
        "`n_select` of `tissue_env.evaluation.TRAIN_SEEDS`; its 5 best re-run on the first `n_valid` of "
        "`VALID_SEEDS` and "
        "the best there run on the first `n_test` of `TEST_SEEDS` (nothing chosen on the test seeds); the reference "
        "policy "
        "(`agents.reference_policy`) and, where one is defined, an oracle that sees the hidden patient draws, on "
        "the same test seeds.  Returns: mean [95 % t interval]; paired = reference - best constant, seed by seed. "
        "A row's own command is in results/discrimination.json.")
    rows = []
    for name in TASKS:
        if name not in saved:
            continue
        r = saved[name]["row"]
        rows.append([r["task"], f"{r['n_test']} ({r['n_select']})", r["grid"],
                     tuple(round(x, 2) for x in r["best_constant"]), r["no_therapy"], r["constant"], r["reference"],
                     r["oracle"], f"**{r['paired']}**" + (" wins" if r["wins"] else ""), r["ref_outcomes"],
                     r["const_outcomes"]])
    lines += report.table(["task", "test (select) seeds", "grid", "best constant", "no therapy", "best constant",
                           "reference", "oracle", "reference - constant (paired)", "reference outcomes",
                           "constant outcomes"], rows)
    ex = [[saved[n]["row"]["task"], label, e["return"], e["minus_constant"], e["minus_reference"], e["outcomes"]]
          for n in TASKS if n in saved for label, e in saved[n]["row"].get("extras", {}).items()]
    if ex:
        lines += ["", "Other policies on the same test seeds (paired differences):", ""]
        lines += report.table(["task", "policy", "return", "minus best constant", "minus reference", "outcomes"], ex)
    lines += ["", "The trade-offs and reference policies (`tissue_env.envs.tasks.TASK_CARDS`):", ""]
    lines += [f"- **{TASK_CARDS[n].id}**: {TASK_CARDS[n].tradeoff} Reference: {TASK_CARDS[n].reference}"
              for n in TASKS if n in saved]
    report.write(out / "discrimination.md", lines, echo=True)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
