"""The leaderboard's rliable aggregates and its scores file (studies.benchmark.rl_report)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import rliable  # noqa: F401  ([test] installs it: a broken install fails here, not skips)

from studies.benchmark import rl_report

TASKS = ["a", "b", "c", "d"]


def _scores(per_algo):
    """per_algo: {algorithm: (runs x tasks) mean returns}; no therapy 0, reference 10 on every task."""
    out = {"schema": rl_report.SCHEMA, "tasks": {}, "runs": []}
    for name, mat in per_algo.items():
        mat = np.atleast_2d(mat)
        for i, row in enumerate(mat):
            for t, ret in zip(TASKS, row):
                recs = [{"seed": s, "return": ret + d} for s, d in ((1, -1.0), (2, 1.0))]
                seed = None if mat.shape[0] == 1 and name in ("reference", "best_constant") else i
                out["runs"].append(rl_report.run_entry(name, seed, t, f"id/{t}", recs, 0.0, 10.0,
                                                       {"timesteps": 100, "commit": "x"}))
    return out


def test_scores_are_normalised_to_no_therapy_and_reference_and_the_file_round_trips(tmp_path):
    s = _scores({"reference": [10, 10, 10, 10], "algo": [[5, 5, 5, 5], [10, 0, 10, 0]]})
    r = next(r for r in s["runs"] if r["algorithm"] == "algo" and r["training_seed"] == 0 and r["task"] == "a")
    assert r["score"] == pytest.approx(0.5) and [e["score"] for e in r["episodes"]] == pytest.approx([0.4, 0.6])
    assert {"algorithm", "training_seed", "budget", "commit", "task", "env_id", "split", "episodes"} <= set(r)
    rl_report.write(s, tmp_path / "scores.json")
    back = json.loads((tmp_path / "scores.json").read_text())
    np.testing.assert_allclose(rl_report.rliable_matrix(back, "algo", TASKS), [[0.5] * 4, [1, 0, 1, 0]])
    assert rl_report.rliable_matrix(back, "algo", TASKS + ["e"]) is None


def test_iqm_optimality_gap_and_probability_of_improvement_on_known_cases():
    s = _scores({"reference": [10, 10, 10, 10], "best_constant": [5, 5, 5, 5],
                 "perfect": [[10, 10, 10, 10]] * 3, "half": [[5, 5, 5, 5]] * 3})
    g = rl_report.aggregates(s, TASKS, reps=500)
    assert g["perfect"]["iqm"] == pytest.approx(1.0) and g["perfect"]["optimality_gap"] == pytest.approx(0.0)
    assert g["half"]["iqm"] == pytest.approx(0.5) and g["half"]["optimality_gap"] == pytest.approx(0.5)
    assert g["perfect"]["p_improve_reference"] == pytest.approx(0.5)     # ties count half
    assert g["perfect"]["p_improve_best_constant"] == pytest.approx(1.0)
    assert g["half"]["p_improve_reference"] == pytest.approx(0.0)
    lo, hi = g["half"]["iqm_ci"]
    assert lo <= 0.5 <= hi


def test_the_long_runs_of_the_families_chosen_per_task_aggregate_as_one_agent():
    """The protocol's agent uses PPO-norm on one task and SAC on another; across the tasks its runs are one
    algorithm (``chosen-long``), with the training seeds present on every task."""
    s = {"schema": rl_report.SCHEMA, "tasks": {}, "runs": []}
    for t, fam in zip(TASKS, ("PPO-norm", "PPO-norm", "SAC", "PPO-norm")):
        for seed in ((0, 1) if t != "c" else (0,)):
            recs = [{"seed": 1, "return": 8.0}]
            s["runs"].append(rl_report.run_entry(f"{fam}-long", seed, t, f"id/{t}", recs, 0.0, 10.0))
    s["runs"].append(rl_report.run_entry("reference", None, "a", "id/a", [{"seed": 1, "return": 10.0}], 0.0, 10.0))
    g = rl_report.aggregates(s, TASKS, reps=200)
    assert "PPO-norm-long" not in g and "SAC-long" not in g
    assert g[rl_report.CHOSEN_LONG]["runs"] == 1                 # seed 1 has no run on task c
    assert g[rl_report.CHOSEN_LONG]["iqm"] == pytest.approx(0.8)


def test_the_bootstrap_intervals_are_the_same_for_the_same_seed():
    """rliable draws from numpy's global generator: aggregates seeds it, so a report made twice is the same, and
    the caller's generator is left as it was."""
    import numpy as np

    rng = np.random.default_rng(1)
    s = _scores({"reference": [10, 10, 10, 10], "best_constant": [5, 5, 5, 5],
                 "noisy": [list(rng.uniform(2, 12, 4)) for _ in range(4)]})
    np.random.seed(123)
    before = np.random.random()
    np.random.seed(123)
    one = rl_report.aggregates(s, TASKS, reps=300)
    after = np.random.random()
    two = rl_report.aggregates(s, TASKS, reps=300)
    assert one == two and one["noisy"]["iqm_ci"][0] < one["noisy"]["iqm_ci"][1]
    assert after == before
    assert rl_report.aggregates(s, TASKS, reps=300, seed=1)["noisy"]["iqm_ci"] != one["noisy"]["iqm_ci"]
