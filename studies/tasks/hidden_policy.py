"""What the biopsy task's agents give each hidden phenotype (results/hidden_policy.md).

    python -m studies.tasks.hidden_policy [--valid 40] [--models models/zoo]

On validation patients (``VALID_SEEDS``, never the test ones), for the
reference, the oracle and every long run of the family chosen on validation
(``models/zoo/hidden/*-long_s*``): per mutant phenotype (the env's hidden
variant, a0 or p0), the patients cured, the mean return, and the mean dose of
each therapy over the episode and over its first ``--early`` control steps,
with the share of steps on which the matching therapy (raise_a0 for an a0
mutant, lower_p0 for a p0 one) gets the larger dose.  It tells apart "does
not read the phenotype" (the same doses for both), "reads it but doses the
wrong therapy" and "gives the right therapy too weakly to cure".
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli

SCRIPT = "-m studies.tasks.hidden_policy"
TASK = "hidden"


class Logged:
    """An agent whose ``predict`` keeps every action it returned (one episode at a time, serial)."""

    def __init__(self, agent):
        self.agent, self.actions = agent, []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        a, state = self.agent.predict(obs, state, episode_start, deterministic=deterministic)
        self.actions.append(np.clip(np.asarray(a, np.float64).reshape(-1), 0.0, 1.0))
        return a, state


def trace(make_agent, tid, seeds, overrides=None):
    """Per seed: the episode's record (tissue_env.evaluation.run_episode) and its (steps x therapies) doses;
    ``make_agent(config)`` builds the agent for the env's config (``overrides`` applied, as the leaderboard
    runs it).  One serial evaluation: the logged actions are cut into episodes by the records' step counts."""
    from tissue_env.evaluation import evaluate

    logs = []

    def factory(config):
        logs.append(Logged(make_agent(config)))
        return logs[-1]

    recs = evaluate(factory, tid, seeds, overrides=overrides)
    doses = np.split(np.array(logs[0].actions), np.cumsum([r["steps"] for r in recs])[:-1])
    return list(zip(recs, doses))


def matching(config):
    """{phenotype: the index of the therapy that acts on its mutant} (``Therapy.target``)."""
    return {t.target: i for i, t in enumerate(config.therapies) if t.target is not None}


def rows_for(name, episodes, early, right):
    rows = []
    for v in sorted({r["variant"] for r, _ in episodes}):
        eps = [(r, a) for r, a in episodes if r["variant"] == v]
        k = right.get(v)
        per_step = [a.mean(axis=0) for _, a in eps]
        first = [a[:early].mean(axis=0) for _, a in eps]
        larger = ([float(np.mean(a[:, k] > np.delete(a, k, axis=1).max(axis=1))) for _, a in eps]
                  if k is not None else [np.nan])
        rows.append([name, v, f"{sum(r['outcome'] == 'extinct' for r, _ in eps)}/{len(eps)}",
                     f"{np.mean([r['return'] for r, _ in eps]):.1f}",
                     " / ".join(f"{x:.2f}" for x in np.mean(per_step, axis=0)),
                     " / ".join(f"{x:.2f}" for x in np.mean(first, axis=0)),
                     f"{100 * np.mean(larger):.0f} %", f"{np.mean([r['steps'] for r, _ in eps]):.0f}"])
    return rows


def main(argv=None):
    from agents import load_sb3
    from studies.benchmark.leaderboard import scripted_agent, task_id
    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.evaluation import VALID_SEEDS
    from tissue_env.training import torch_threads

    ap = cli.parser(__doc__)
    ap.add_argument("--valid", type=int, default=40, help="validation seeds (the first N of VALID_SEEDS)")
    ap.add_argument("--early", type=int, default=10, help="control steps counted as the episode's start")
    ap.add_argument("--models", default="models/zoo")
    args = cli.parse(ap, SCRIPT, argv)
    torch_threads()
    tid = task_id(TASK)
    right = matching(make_registered(tid).config)
    seeds = list(VALID_SEEDS[:args.valid])
    agents = {}
    for name in ("reference", "oracle"):
        agents[name] = scripted_agent(TASK, name)
    for d in sorted(Path(args.models, TASK).glob("*-long_s*")):
        if (d / "final.zip").exists():
            model = load_sb3(d / "final.zip", env=tid)
            agents[d.name] = (lambda c, m=model: m), None
    rows, raw = [], {}
    for name, (fac, over) in agents.items():
        eps = trace(fac, tid, seeds, over)
        rows += rows_for(name, eps, args.early, right)
        raw[name] = [dict(r, doses=a.tolist()) for r, a in eps]
    lines = report.header(
        "The biopsy task: what each agent gives each hidden phenotype", args.command,
        f"{len(seeds)} validation patients (`VALID_SEEDS[:{args.valid}]`), reference fidelity, deterministic "
        "actions. Doses: mean per control step, raise_a0 / lower_p0; matching therapy larger: share of steps on "
        "which the therapy that acts on this patient's mutant gets the larger dose.")
    lines += report.table(["agent", "phenotype", "cured", "return", "dose per step", f"dose, first {args.early} steps",
                           "matching therapy larger", "steps"], rows)
    out = Path(args.out)
    report.write(out / "hidden_policy.md", lines)
    (out / "hidden_policy.json").write_text(json.dumps({"command": args.command, "seeds": seeds, "episodes": raw},
                                                       default=float))
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
