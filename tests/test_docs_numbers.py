"""The numbers docs/benchmark.md quotes from results/leaderboard.json are the
file's: a checked list of (task, agent, phrase); each phrase is rendered from
the leaderboard's row and must appear in the page as written (whitespace and
line breaks aside).  A rerun of the leaderboard that moves a figure, or a
page edited by hand, fails here with the phrase the file gives now.  The
fresh test set's figures are checked the same way against
results/fresh_test.json (FRESH_CLAIMS).

Placeholders of a phrase, from the row of (task, agent):
``{paired}`` / ``{ref}`` / ``{ret}``: the paired difference against the best
constant, against the reference, and the mean return, each "mean [lo, hi]"
as the leaderboard prints it with an explicit sign on the mean (``*_raw``:
without the added sign; ``*_mean``: the mean alone); ``{n_<outcome>}``: the
episodes that ended so (pooled over seeds for a mean row); ``{episodes}``:
all its episodes; ``{failure}``; ``{steps:.0f}``, ``{dose:.1f}``.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEADERBOARD = ROOT / "results" / "leaderboard.json"

MEAN5 = "(mean of 5 seeds)"
MEAN3 = "(mean of 3 seeds)"
BENCH = "docs/benchmark.md"

# (page, task, agent, phrase as the page writes it)
CLAIMS = [
    # the protocol's agent since 2026-12-24: the residual agents (results/protocol_choice.md)
    (BENCH, "resistance", f"PPO-norm-residual {MEAN5}", "beats the best constant ({paired}) and is level with "
     "the reference ({ref}); seed 2"),
    (BENCH, "resistance", "PPO-norm-residual_s2", "seed 2 alone beats it ({ref}),"),
    (BENCH, "resistance", "PPO-norm-residual_s4", "seed 4 alone is level with it ({ref})"),
    (BENCH, "resistance", f"PPO-norm-residual {MEAN5}", "{n_progression} of {episodes} episodes progress"),
    (BENCH, "toxicity", f"PPO-norm-residual {MEAN5}", "beats the best constant ({paired}) and is level with "
     "the reference ({ref}), no episode on the toxicity limit in {episodes}"),
    (BENCH, "collateral", f"PPO-norm-residual {MEAN5}", "{ref} against the reference, {n_extinct} cures in "
     "{episodes}."),
    (BENCH, "hidden", f"PPO-norm-residual {MEAN5}", "beats the reference ({ref}), the one task where it does, "
     "and the best constant ({paired}); {n_fixed} of {episodes} episodes fix"),
    # resistance
    (BENCH, "resistance", f"PPO-norm-long {MEAN5}", "beats the best constant ({paired}) and is not told apart "
     "from the reference ({ref})"),
    (BENCH, "resistance", "PPO-norm-long_s4", "seed 4 alone beats it ({ref})"),
    (BENCH, "resistance", "PPO-norm-long_s0", "is the lowest ({ref})"),
    (BENCH, "resistance", f"PPO-norm-long {MEAN5}", "in {n_progression} of {episodes} test patients"),
    (BENCH, "resistance", "reference", "the reference in {n_progression} of {episodes}"),
    (BENCH, "resistance", f"PPO-norm {MEAN3}", "fails in {n_progression} of {episodes}."),
    # collateral
    (BENCH, "collateral", f"SAC-long {MEAN5}", "beats the best constant ({paired}) and is not told apart "
     "from the reference ({ref};"),
    (BENCH, "collateral", "SAC-long_s2", "seeds 2 and 3 alone {ref_raw} and"),
    (BENCH, "collateral", "SAC-long_s3", "and {ref_raw}, 100 cures in 100"),
    (BENCH, "collateral", "SAC-long_s0", "in {steps:.0f} control steps with dose {dose:.1f}"),
    (BENCH, "collateral", "reference", "against the reference's {steps:.0f} steps and {dose:.1f}"),
    (BENCH, "collateral", "SAC-long_s0", "({ref_raw} against it)"),
    (BENCH, "collateral", "SAC-long_s1", "{ref_raw} and"),
    (BENCH, "collateral", "SAC-long_s4", "and {ref_raw} against the reference"),
    (BENCH, "collateral", f"SACx2 {MEAN3}", "at 60k (SACx2) it dosed {dose:.1f} and reached the horizon "
     "in {n_horizon} of {episodes} episodes"),
    # hidden
    (BENCH, "hidden", f"PPO-norm-long {MEAN5}", "beats the best constant ({paired}) and is not told apart "
     "from the reference ({ref};"),
    (BENCH, "hidden", "PPO-norm-long_s2", "seeds 2, 3 and 4 alone {ref_mean},"),
    (BENCH, "hidden", "PPO-norm-long_s3", ", {ref_mean} and"),
    (BENCH, "hidden", "PPO-norm-long_s4", "and {ref_mean}, seed 0"),
    (BENCH, "hidden", f"RecurrentPPO {MEAN3}", "learns the best constant's dose ({paired} against the "
     "constant, {ref_raw} against the reference"),
    (BENCH, "hidden", f"PPO {MEAN3}", "and PPO only in part ({ref_raw} against the reference, {paired} "
     "against the constant"),
    (BENCH, "hidden", f"PPO-norm {MEAN3}", "{ref_raw} against the reference, so on this task"),
    # toxicity
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "beats the best constant ({paired}) and stays below the "
     "reference ({ref})"),
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "{n_toxicity} of the {episodes} test episodes end on the "
     "toxicity limit"),
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "the cure comes later ({steps:.0f} control steps"),
    (BENCH, "toxicity", "reference", "against {steps:.0f}, dose"),
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "dose {dose:.1f} against"),
    (BENCH, "toxicity", "reference", "against {dose:.1f}; "),
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "{n_horizon} of {episodes} reach the horizon"),
    (BENCH, "toxicity", f"PPO-norm {MEAN3}", "runs: {ret_raw}, {paired} against the constant and "
     "{ref_raw} against the reference, no failure in {episodes}"),
]

_NUM = r"[-+]?\d+(?:\.\d+)?"
_INTERVAL = re.compile(rf"^({_NUM}) \[({_NUM}), ({_NUM})\]$")


def _signed(s: str) -> str:
    return s if s.startswith(("-", "+")) else "+" + s


def values(row: dict) -> dict:
    """The placeholders of a phrase, from one leaderboard row."""
    out = {"dose": row["dose"], "steps": row["steps"], "failure": row["failure"][0],
           "episodes": sum(row["outcomes"].values())}
    for k in ("extinct", "fixed", "progression", "toxicity", "collapse", "horizon", "error"):
        out[f"n_{k}"] = row["outcomes"].get(k, 0)
    for name, key in (("paired", "paired"), ("ref", "minus_reference"), ("ret", "return")):
        s = row.get(key, "-")
        m = _INTERVAL.match(s)
        if m is None:
            continue
        out[name], out[f"{name}_raw"], out[f"{name}_mean"] = _signed(s), s, _signed(m.group(1))
    return out


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def stale(claims, rows, read) -> list[str]:
    """The claims whose phrase, rendered from ``rows``, is not on its page.

    :param claims: (page, task, agent, phrase) tuples as :data:`CLAIMS`.
    :param rows: the leaderboard's rows (results/leaderboard.json).
    :param read: page path -> its text.
    :returns: one message per claim that does not hold (empty: all hold).
    """
    by = {(r["task"], r["agent"]): r for r in rows}
    bad = []
    for page, task, agent, phrase in claims:
        row = by.get((task, agent))
        if row is None:
            bad.append(f"{page}: results/leaderboard.json has no row ({task}, {agent})")
            continue
        want = phrase.format(**values(row))
        if want not in _flat(read(page)):
            bad.append(f"{page}: should say {want!r} (results/leaderboard.json, {task} / {agent})")
    return bad


def _rows():
    return json.loads(LEADERBOARD.read_text())


FRESH = ROOT / "results" / "fresh_test.json"
# the same phrases, from the fresh test set's rows (results/fresh_test.json, python -m studies.benchmark.fresh_test)
FRESH_CLAIMS = [
    (BENCH, "hidden", f"PPO-norm-residual {MEAN5}", "the same agents score against the reference hidden {ref},"),
    (BENCH, "toxicity", f"PPO-norm-residual {MEAN5}", "toxicity {ref}, resistance"),
    (BENCH, "resistance", f"PPO-norm-residual {MEAN5}", "resistance {ref} and collateral"),
    (BENCH, "collateral", f"PPO-norm-residual {MEAN5}", "and collateral {ref} (the reference bit for bit, "
     "{n_collapse} collapses in {episodes} episodes)"),
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "the five seeds beat the best constant by {paired} and stay below "
     "the reference by {ref}, {n_toxicity} of {episodes} episodes ending on the toxicity limit."),
    (BENCH, "toxicity", f"PPO-norm-long {MEAN5}", "beats the best constant by {paired} and stays below the "
     "reference by {ref}, {n_toxicity} of {episodes} episodes ending on the toxicity limit"),
]


def test_benchmark_page_quotes_the_fresh_test_set():
    """The fresh-set figures (the protocol's changelog, the toxicity paragraph) are results/fresh_test.json's."""
    got = json.loads(FRESH.read_text())
    assert got["seeds"] == "TEST2_SEEDS" and got["n"] == 100, (got["seeds"], got["n"])
    bad = stale(FRESH_CLAIMS, got["rows"], lambda p: (ROOT / p).read_text())
    assert not bad, "\n".join(bad)


def test_benchmark_page_quotes_the_leaderboard():
    bad = stale(CLAIMS, _rows(), lambda p: (ROOT / p).read_text())
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("old,new", [("+2.4 [1.7, 3.2]", "+2.5 [1.7, 3.2]"),   # a moved mean
                                     ("dosed 150.2", "dosed 89.1"),            # the figure this test found stale
                                     ("in 289 of 500", "in 288 of 500"),       # a count
                                     ("+2.8 [2.5, 3.2]", "+2.9 [2.5, 3.2]")])  # the fresh set's
def test_a_planted_stale_number_fails(old, new):
    text = _flat((ROOT / "docs/benchmark.md").read_text())
    assert old in text, f"the planted case {old!r} is no longer on the page: pick another"
    bad = stale(CLAIMS, _rows(), lambda p: text.replace(old, new))
    bad += stale(FRESH_CLAIMS, json.loads(FRESH.read_text())["rows"], lambda p: text.replace(old, new))
    assert len(bad) >= 1 and all("should say" in b for b in bad)


def test_a_moved_leaderboard_figure_fails():
    rows = _rows()
    for r in rows:
        if r["task"] == "collateral" and r["agent"] == f"SAC-long {MEAN5}":
            r["paired"] = "44.5 [10.5, 78.4]"
    bad = stale(CLAIMS, rows, lambda p: (ROOT / p).read_text())
    assert any("+44.5 [10.5, 78.4]" in b for b in bad)


FIDELITY = ROOT / "results" / "fidelity.json"
TASKS_PAGE = "docs/tasks.md"
# docs/tasks.md's fidelity figures from results/fidelity.json (python -m studies.tasks.fidelity), recomputed:
# (task, what, level, decimals, phrase); what: a policy ("reference", "constant": its level - reference fidelity,
# paired), "advantage" (reference policy - constant at the level, paired) or "change" (that advantage at the
# level - at the reference fidelity)
FIDELITY_CLAIMS = [
    ("resistance", "advantage", "reference", 1, "on resistance {v}, toxicity"),
    ("toxicity", "advantage", "reference", 2, "toxicity {v}, collateral"),
    ("collateral", "advantage", "reference", 1, "collateral {v}, hidden"),
    ("hidden", "advantage", "reference", 1, "hidden {v}: every task"),
    ("collateral", "change", "fast", 1, "({v} at `fast`,"),
    ("collateral", "change", "faster", 1, ", {v} at `faster`: the"),
    ("hidden", "change", "fast", 1, "hidden's ({v}"),
    ("hidden", "change", "faster", 1, "and {v})."),
    ("toxicity", "reference", "faster", 2, "at `faster`, {v} (better"),
    ("collateral", "constant", "fast", 1, "collateral constant at `fast` ({v})"),
    ("hidden", "reference", "fast", 1, "reference policy ({v} at `fast`,"),
    ("hidden", "reference", "faster", 1, ", {v} at `faster`: 3 fixations"),
]


def _interval_text(iv, decimals):
    return f"{iv.mean:+.{decimals}f} [{iv.lo:.{decimals}f}, {iv.hi:.{decimals}f}]"


def fidelity_stale(saved, text):
    """The FIDELITY_CLAIMS whose phrase, recomputed from ``saved`` (results/fidelity.json), is not in ``text``.

    :param saved: the content of results/fidelity.json (``records``: {"<task>/<policy>": {level: records}})
    :param text: docs/tasks.md's text
    :returns: one message per claim that does not hold
    """
    from studies.tasks.fidelity import change_of_advantage
    from tissue_env.evaluation import paired

    recs = saved["records"]

    def policy(task, kind):
        return next(v for k, v in recs.items() if k.startswith(f"{task}/{kind}"))

    bad = []
    for task, what, level, decimals, phrase in FIDELITY_CLAIMS:
        ref, const = policy(task, "reference"), policy(task, "constant")
        if what == "change":
            iv = change_of_advantage(ref[level], const[level], ref["reference"], const["reference"])
        elif what == "advantage":
            iv = paired(ref[level], const[level])
        else:
            got = ref if what == "reference" else const
            iv = paired(got[level], got["reference"])
        want = phrase.format(v=_interval_text(iv, decimals))
        if want not in _flat(text):
            bad.append(f"{TASKS_PAGE}: should say {want!r} (results/fidelity.json, {task} / {what} / {level})")
    return bad


def test_tasks_page_quotes_the_fidelity_study():
    saved = json.loads(FIDELITY.read_text())
    assert saved["split"] == "valid", "docs/tasks.md quotes the validation-patient comparison"
    bad = fidelity_stale(saved, (ROOT / TASKS_PAGE).read_text())
    assert not bad, "\n".join(bad)


def test_a_planted_stale_fidelity_number_fails():
    text = _flat((ROOT / TASKS_PAGE).read_text())
    old = "+0.18 [0.02, 0.35]"
    assert old in text, f"the planted case {old!r} is no longer on the page: pick another"
    bad = fidelity_stale(json.loads(FIDELITY.read_text()), text.replace(old, "+0.18 [0.02, 0.36]"))
    assert len(bad) == 1 and "should say" in bad[0]
