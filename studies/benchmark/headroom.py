"""Headroom per task: how far the reference policy and the protocol's agent are
from the planner's ceiling, on the same test patients.

    python -m studies.benchmark.headroom [--ceiling results/ceiling_z1.645.json] [--leaderboard-runs runs/leaderboard]
        [--family-choice results/family_choice.json] [--protocol-choice results/protocol_choice.json]
        [--observed results/ceiling_z1.645_obs32.json] [--out results]

Reads the ceiling study's test records (``python -m studies.benchmark.ceiling
--split test``; by default the planner chosen on validation patients,
``--switch-z 1.645``, which is never below the reference there while z = 0
collapses a collateral patient at the doubled budget: results/ceiling_valid*.md;
the planner at its largest budget, the reference and the best
constant on the first ``n`` test patients) and the leaderboard's records of
the same patients (``runs/leaderboard/``: no therapy, and the protocol's
agent, results/protocol_choice.json's: the family chosen on validation trained
long or the residual agents, whichever won on validation; its return per patient
the mean over its training seeds).  Nothing is run and nothing is chosen here:
the patients, the budget and the agent were fixed before.  Writes
``<out>/headroom.md`` and ``.json``: per task the ceiling, the reference and
the agent (mean [95 % t interval]), ceiling - reference and ceiling - agent
(paired, patient by patient), the normalised scores with the ceiling as the
top (0 = no therapy, 1 = ceiling) beside the reference-based one (1 = the
reference), and the share of the reference-to-ceiling gap the agent closes.
Where the observation-only ceiling was measured on the same patients
(``ceiling --particles K``, ``agents.BeliefPlanner``; ``--observed``, by
default the ``<ceiling>_obs<K>.json`` beside ``--ceiling``), a second table
sets the agent against it: observed - reference, full - observed (what
seeing the whole patient is worth) and the gap the agent closes to it.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.evaluation import paired, returns, seed_mean, t_interval
from tissue_env.training.zoo import LONG_SUFFIX

SCRIPT = "-m studies.benchmark.headroom"


def _read(path, what):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: {what} unreadable ({e}); run the study that writes it first") from None


def agent_records(folder, task, label, seeds):
    """The protocol agent's record per patient: the mean return over its training seeds.

    :param folder: the leaderboard's runs (``runs/leaderboard``).
    :param task: the task name.
    :param label: the protocol's agent (``results/protocol_choice.json``, or the chosen family's long runs,
        ``<family>-long``).
    :param seeds: the patients wanted.
    :returns: ``(records, n_seeds)``: one ``{"seed", "return"}`` per patient, and how many training seeds.
    """
    files = sorted(Path(folder).glob(f"{task}-{label}_s*-n*.json"))
    per = [{r["seed"]: r["return"] for r in _read(f, "a leaderboard run")["result"]["records"]} for f in files]
    per = [p for p in per if all(s in p for s in seeds)]
    if not per:
        raise SystemExit(f"{folder}: no run of {label} on {task} covers the test patients {seeds[0]}..")
    # seed_mean: exact where the seeds agree (a residual agent that kept the reference on every seed)
    return [{"seed": s, "return": float(seed_mean([p[s] for p in per]))} for s in seeds], len(per)


def baseline_records(folder, task, name, seeds):
    """A leaderboard baseline's records (``no_therapy``, ``reference``) on ``seeds``.

    :param folder: the leaderboard's runs.
    :param task: the task name.
    :param name: the baseline's name in the run key.
    :param seeds: the patients wanted.
    :returns: its records on those patients.
    """
    files = sorted(Path(folder).glob(f"{task}-{name}-n*.json"))
    if not files:
        raise SystemExit(f"{folder}: no leaderboard run {task}-{name}; run python -m studies.benchmark.leaderboard")
    got = {r["seed"]: r for r in _read(files[-1], "a leaderboard run")["result"]["records"]}
    missing = [s for s in seeds if s not in got]
    if missing:
        raise SystemExit(f"{files[-1]}: no record of the patients {missing}")
    return [got[s] for s in seeds]


def task_row(task, rec, folder, label):
    """One task's headroom row and its numbers.

    :param task: the task name.
    :param rec: the ceiling study's records of the task (``ceiling.json``'s ``tasks[task]``).
    :param folder: the leaderboard's runs.
    :param label: the protocol's agent for the task (see :func:`agent_records`).
    :returns: ``(row, numbers)``.
    """
    planner, plan = max(rec["planner"].items(), key=lambda kv: kv[1]["budget"])
    ceil, ref = plan["records"], rec["reference"]
    seeds = [r["seed"] for r in ceil]
    none = baseline_records(folder, task, "no_therapy", seeds)
    agent, n_train = agent_records(folder, task, label, seeds)
    zero = float(np.mean(returns(none)))
    top, mid = float(np.mean(returns(ceil))) - zero, float(np.mean(returns(ref))) - zero
    a_mean = float(np.mean(returns(agent)))
    gap = paired(ceil, ref)
    closed = (a_mean - zero - mid) / (top - mid) if gap.lo > 0 else float("nan")
    nums = {"planner": planner, "budget": plan["budget"], "n": len(seeds), "ceiling": top + zero,
            "reference": mid + zero, "agent": a_mean, "no_therapy": zero,
            "ceiling_minus_reference": list(_iv(gap)),
            "ceiling_minus_agent": list(_iv(paired(ceil, agent))),
            "agent_minus_reference": list(_iv(paired(agent, ref))),
            "score_ceiling_reference": mid / top, "score_ceiling_agent": (a_mean - zero) / top,
            "score_reference_agent": (a_mean - zero) / mid, "gap_closed": closed, "agent_family": label,
            "agent_training_seeds": n_train, "seeds": seeds, "ceiling_records": ceil}
    row = [task, len(seeds), str(t_interval(returns(ceil))), str(t_interval(returns(ref))),
           f"{t_interval(returns(agent))} ({label}, {n_train} seeds)", str(gap), str(paired(ceil, agent)),
           str(paired(agent, ref)), f"{mid / top:.3f}", f"{(a_mean - zero) / top:.3f}",
           f"{(a_mean - zero) / mid:.3f}",
           "-" if closed != closed else f"{closed:.2f}"]
    return row, nums


def _iv(iv):
    return iv.mean, iv.lo, iv.hi


def observed_row(task, rec, nums, folder, label):
    """One task's row for the observation-only ceiling (``agents.BeliefPlanner``), on the full ceiling's patients.

    :param task: the task name.
    :param rec: the observation-only ceiling study's records of the task (its ``tasks[task]``).
    :param nums: the task's full-information numbers (:func:`task_row`'s), for its patients.
    :param folder: the leaderboard's runs.
    :param label: the protocol's agent for the task.
    :returns: ``(row, numbers)``.
    :raises SystemExit: the two studies' patients differ.
    """
    planner, plan = max(rec["planner"].items(), key=lambda kv: kv[1]["budget"])
    obs, ref = plan["records"], rec["reference"]
    seeds = [r["seed"] for r in obs]
    if len(seeds) != nums["n"] or seeds != nums["seeds"]:
        raise SystemExit(f"{task}: the observation-only ceiling's patients ({seeds[0]}.., {len(seeds)}) are not "
                         f"the full ceiling's ({nums['seeds'][0]}.., {nums['n']}); run both on the same")
    full = nums["ceiling_records"]
    agent, _ = agent_records(folder, task, label, seeds)
    zero = nums["no_therapy"]
    top, mid = float(np.mean(returns(obs))) - zero, float(np.mean(returns(ref))) - zero
    a_mean = float(np.mean(returns(agent)))
    gap = paired(obs, ref)
    closed = (a_mean - zero - mid) / (top - mid) if gap.lo > 0 else float("nan")
    out = {"planner": planner, "budget": plan["budget"], "n": len(seeds), "observed_ceiling": top + zero,
           "observed_minus_reference": list(_iv(gap)), "full_minus_observed": list(_iv(paired(full, obs))),
           "observed_minus_agent": list(_iv(paired(obs, agent))), "score_observed_agent": (a_mean - zero) / top,
           "gap_closed_observed": closed}
    row = [task, len(seeds), str(t_interval(returns(obs))), f"{nums['ceiling']:.2f}", f"{nums['reference']:.2f}",
           f"{a_mean:.2f}", str(gap), str(paired(full, obs)), str(paired(obs, agent)), f"{(a_mean - zero) / top:.3f}",
           "-" if closed != closed else f"{closed:.2f}"]
    return row, out


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--ceiling", default="results/ceiling_z1.645.json",
                    help="the ceiling study's test records (default: the planner chosen on validation patients)")
    ap.add_argument("--leaderboard-runs", default="runs/leaderboard", help="the leaderboard's runs")
    ap.add_argument("--family-choice", default="results/family_choice.json", help="the family chosen per task")
    ap.add_argument("--protocol-choice", default=None,
                    help="the protocol's agent per task, long runs or residual (default: protocol_choice.json beside "
                         "--family-choice); where absent, the family's long runs")
    ap.add_argument("--observed", default=None,
                    help="the observation-only ceiling's test records (ceiling --particles K; default: the "
                         "<ceiling>_obs<K>.json beside --ceiling, if there is one)")
    return cli.parse(ap, SCRIPT, argv)


def _observed_path(args):
    if args.observed:
        return Path(args.observed)
    found = sorted(Path(args.ceiling).parent.glob(Path(args.ceiling).stem + "_obs*.json"))
    return found[-1] if found else None


def run_study(args):
    ceiling = _read(args.ceiling, "the ceiling study's records")
    chosen = {t: f + LONG_SUFFIX for t, f in _read(args.family_choice, "the family choice")["chosen"].items()}
    protocol = Path(args.protocol_choice or Path(args.family_choice).parent / "protocol_choice.json")
    if protocol.exists():
        chosen.update(_read(protocol, "the protocol choice")["chosen"])
    rows, dump = [], {}
    for task, rec in ceiling["tasks"].items():
        row, dump[task] = task_row(task, rec, args.leaderboard_runs, chosen[task])
        rows.append(row)
    lines = report.header(
        "Headroom: the reference and the protocol's agent against the planner's ceiling", args.command,
        f"Patients: the ceiling study's test patients ({args.ceiling}: {ceiling['command']}), the same in every "
        f"column; no therapy and the agent from the leaderboard's records of those patients "
        f"({args.leaderboard_runs}; "
        f"the agent = the protocol's (results/protocol_choice.md: the chosen family's long runs or the residual "
        f"agents, chosen on validation), its return per patient the mean over its training seeds). Ceiling = "
        f"the planner at the study's largest budget. Returns: mean [95 % t interval]; "
        f"differences paired patient by patient. Scores: (return - no therapy) / (top - no therapy), the top "
        f"being the ceiling ('/ ceiling') or the reference ('/ reference', the leaderboard's). Gap closed: "
        f"(agent - reference) / (ceiling - reference), shown where the ceiling is above the reference (paired "
        f"interval above 0).")
    lines += report.table(["task", "n", "ceiling", "reference", "agent", "ceiling - reference", "ceiling - agent",
                           "agent - reference", "reference / ceiling", "agent / ceiling", "agent / reference",
                           "gap closed"], rows)
    observed = _observed_path(args)
    if observed is not None:
        seen = _read(observed, "the observation-only ceiling's records")
        rows2 = []
        for task, rec in seen["tasks"].items():
            row, dump[task]["observed"] = observed_row(task, rec, dump[task], args.leaderboard_runs, chosen[task])
            rows2.append(row)
        lines += ["", "## The observation-only planner: what the agent's information allows", "",
                  f"`agents.BeliefPlanner` ({observed}: {seen['command']}): the same planner, its futures "
                  f"started from a particle belief of training patients weighed by the observations alone, not "
                  f"from the live patient. On the full ceiling's patients; the agent as above. Full - observed: "
                  f"what seeing the whole patient is worth. Gap closed: (agent - reference) / (observed - "
                  f"reference), where the observed ceiling is above the reference.", ""]
        lines += report.table(["task", "n", "observed ceiling", "full ceiling", "reference", "agent",
                               "observed - reference", "full - observed", "observed - agent",
                               "agent / observed", "gap closed"], rows2)
    for nums in dump.values():   # what the tables were built from, not what they report
        nums.pop("ceiling_records")
    out = Path(args.out)
    report.write(out / "headroom.md", lines, echo=True)
    from tissue_env._files import write_json

    write_json(out / "headroom.json", {"command": args.command, "ceiling": ceiling["command"],
                                       "observed": None if observed is None else str(observed), "tasks": dump})
    return dump


def main(argv=None):
    return run_study(parse_args(argv))


if __name__ == "__main__":
    main()
