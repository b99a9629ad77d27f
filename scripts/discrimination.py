"""Does each therapy task discriminate?  The best constant dose of a grid
against the task's reference policy (and an oracle), paired on common test
seeds; writes results/discrimination.md and results/discrimination.json.

Protocol: the constant grid (>= 11 levels for one therapy, >= 6 per therapy
otherwise) is scored on ``--select`` TRAIN seeds; its ``--top`` best are
then run on the TEST seeds and the best of those *on the test seeds* is the
constant reported (a choice that favours the constant); the reference
policy and the oracle run on the same test seeds.  Paired difference =
reference - best constant, seed by seed, with its 95 % t interval.

    python scripts/discrimination.py                       # every task, 100 test seeds (about 15 min on 2 cores)
    python scripts/discrimination.py --tasks toxicity --test 24 --select 8   # quick
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents import ConstantDose, PhenotypeInference, ToxicityAware, reference_policy  # noqa: E402
from tissue_env.bench import (  # noqa: E402
    TEST_SEEDS,
    TRAIN_SEEDS,
    best_constants,
    constant_grid,
    evaluate,
    outcomes,
    paired,
    returns,
    t_interval,
)
from tissue_env.envs import ENV_IDS  # noqa: E402
from tissue_env.envs.tasks import TASK_CARDS  # noqa: E402


def oracle(name):
    """(factory, overrides) of the task's oracle, or None."""
    if name == "hidden":
        return (lambda cfg: PhenotypeInference(cfg, oracle=True, predictor="full"),
                {"privileged": True, "observation": "vector", "biopsy": None})
    if name == "toxicity":
        return (lambda cfg: _ToxOracle(cfg), {"privileged": True})
    return None


class _ToxOracle(ToxicityAware):
    """ToxicityAware that reads the patient's sensitivity from the privileged observation."""

    def doses(self, obs):
        self.known_gain = float(obs[self.ix["tox_gain"]])
        if self._state is not None:
            self._state["g"] = self.known_gain
        return super().doses(obs)


def levels_for(k):
    return 11 if k == 1 else 6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="resistance,toxicity,collateral,hidden")
    ap.add_argument("--test", type=int, default=100, help="test seeds (the first N of TEST_SEEDS)")
    ap.add_argument("--select", type=int, default=24, help="train seeds to score the constant grid on")
    ap.add_argument("--top", type=int, default=5, help="best constants re-run on the test seeds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "discrimination"))
    a = ap.parse_args(argv)
    test = list(TEST_SEEDS[: a.test])
    sel = list(TRAIN_SEEDS[: a.select])
    by_name = {v: k for k, v in ENV_IDS.items()}
    rows, dump = [], {}
    c_all = time.time()
    for name in a.tasks.split(","):
        task = by_name[name]
        from tissue_env.envs.therapy_env import make_registered

        k = len(make_registered(task).config.therapies)
        c0 = time.time()
        grid = constant_grid(k, levels_for(k))
        top = best_constants(ConstantDose, task, grid, sel, top=a.top, workers=a.workers)
        cands = [(d, evaluate(lambda cfg, d=d: ConstantDose(cfg, list(d)), task, test, workers=a.workers))
                 for d, _ in top]
        best_d, best = max(cands, key=lambda x: returns(x[1]).mean())
        none = evaluate(lambda cfg, k=k: ConstantDose(cfg, [0.0] * k), task, test, workers=a.workers)
        ref = evaluate(lambda cfg, task=task: reference_policy(task, cfg), task, test, workers=a.workers)
        orc = oracle(name)
        orc_rec = evaluate(orc[0], task, test, overrides=orc[1], workers=a.workers) if orc else None
        d = paired(ref, best)
        row = {"task": task, "grid": f"{levels_for(k)}^{k}", "best_constant": best_d,
               "no_therapy": str(t_interval(returns(none))), "constant": str(t_interval(returns(best))),
               "reference": str(t_interval(returns(ref))), "oracle": str(t_interval(returns(orc_rec))) if orc else "-",
               "paired": str(d), "excludes_0": bool(d.lo > 0 or d.hi < 0), "wins": bool(d.lo > 0),
               "ref_outcomes": outcomes(ref), "const_outcomes": outcomes(best), "seconds": round(time.time() - c0)}
        rows.append(row)
        dump[name] = {"row": row, "constant": best, "reference": ref, "oracle": orc_rec, "none": none}
        print(json.dumps(row), flush=True)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = "python scripts/discrimination.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = ["# Do the therapy tasks discriminate?", "",
             f"Command: `{cmd.strip()}`; {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC; {platform.node()} "
             f"({platform.processor() or platform.machine()}, {a.workers} workers); {time.time() - c_all:.0f} s.",
             "", f"Test seeds: the first {a.test} of `tissue_env.bench.TEST_SEEDS`; the constant grid scored on the "
             f"first {a.select} of `TRAIN_SEEDS`, its {a.top} best re-run on the test seeds and the best there "
             f"reported.  Returns: mean [95 % t interval]; paired = reference - best constant, seed by seed.", "",
             "| task | grid | best constant | no therapy | best constant | reference | oracle | reference - constant "
             "(paired) | reference outcomes | constant outcomes |", "|" + "---|" * 10]
    for r in rows:
        lines.append(f"| {r['task']} | {r['grid']} | {tuple(round(x, 2) for x in r['best_constant'])} | "
                     f"{r['no_therapy']} | {r['constant']} | {r['reference']} | {r['oracle']} | **{r['paired']}**"
                     f"{' (wins)' if r['wins'] else ''} | {r['ref_outcomes']} | {r['const_outcomes']} |")
    lines += ["", "Trade-offs and reference policies: `tissue_env.envs.tasks.TASK_CARDS`:", ""]
    for name in a.tasks.split(","):
        c = TASK_CARDS[name]
        lines.append(f"- **{c.id}**: {c.tradeoff} Reference: {c.reference}")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(
        {n: {"row": v["row"], **{k: v[k] for k in ("constant", "reference", "oracle", "none")}}
         for n, v in dump.items()}, default=lambda o: o if not isinstance(o, np.generic) else o.item()))
    print(out.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()
