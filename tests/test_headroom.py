"""The headroom table: the reference and the protocol's agent against the planner's ceiling, paired on the
ceiling study's test patients, scored with the ceiling as the top."""
from __future__ import annotations

import json

import pytest

from studies.benchmark import headroom

SEEDS = [100_000, 100_001, 100_002, 100_003]


def _run(folder, key, returns):
    folder.mkdir(parents=True, exist_ok=True)
    recs = [{"seed": s, "return": r, "outcome": "extinct"} for s, r in zip(SEEDS, returns)]
    (folder / f"{key}.json").write_text(json.dumps({"ok": True, "key": key, "result": {"records": recs}}))


def _files(tmp_path, agent_seeds):
    runs = tmp_path / "lb"
    _run(runs, "toxicity-no_therapy-n100", [-100.0] * 4)
    for i, rets in enumerate(agent_seeds):
        _run(runs, f"toxicity-PPO-norm-long_s{i}-n100", rets)
    _run(runs, "toxicity-SAC-long_s0-n100", [0.0] * 4)   # another family: not the protocol's agent
    rec = lambda rets: [{"seed": s, "return": r} for s, r in zip(SEEDS, rets)]  # noqa: E731
    ceiling = {"command": "python -m studies.benchmark.ceiling --split test --n 4", "seeds": SEEDS,
               "tasks": {"toxicity": {"reference": rec([-20.0, -22.0, -18.0, -20.0]), "best_constant": [],
                                      "planner": {"small": {"budget": 8, "records": rec([-50.0] * 4)},
                                                  "big": {"budget": 16, "records": rec([-10.0, -11.0, -9.0, -10.0])}}}}}
    (tmp_path / "ceiling.json").write_text(json.dumps(ceiling))
    (tmp_path / "choice.json").write_text(json.dumps({"chosen": {"toxicity": "PPO-norm"}}))
    return ["--ceiling", str(tmp_path / "ceiling.json"), "--leaderboard-runs", str(runs),
            "--family-choice", str(tmp_path / "choice.json"), "--out", str(tmp_path)]


def test_headroom_pairs_the_ceiling_with_the_reference_and_the_agent(tmp_path):
    argv = _files(tmp_path, [[-16.0, -16.0, -14.0, -14.0], [-14.0, -14.0, -16.0, -16.0]])
    got = headroom.main(argv)["toxicity"]
    assert got["planner"] == "big" and got["budget"] == 16 and got["n"] == 4       # the largest budget
    assert got["ceiling"] == pytest.approx(-10.0) and got["reference"] == pytest.approx(-20.0)
    assert got["agent"] == pytest.approx(-15.0) and got["agent_training_seeds"] == 2   # mean over seeds
    assert got["ceiling_minus_reference"][0] == pytest.approx(10.0) and got["ceiling_minus_reference"][1] > 0
    assert got["ceiling_minus_agent"][0] == pytest.approx(5.0)
    assert got["score_ceiling_reference"] == pytest.approx(80 / 90)
    assert got["score_ceiling_agent"] == pytest.approx(85 / 90)
    assert got["score_reference_agent"] == pytest.approx(85 / 80)
    assert got["gap_closed"] == pytest.approx(0.5)                                  # half-way to the ceiling
    md = (tmp_path / "headroom.md").read_text()
    assert "| toxicity | 4 |" in md and "PPO-norm-long, 2 seeds" in md


def test_headroom_refuses_an_agent_missing_the_patients(tmp_path):
    argv = _files(tmp_path, [])
    with pytest.raises(SystemExit, match="no run of PPO-norm-long on toxicity"):
        headroom.main(argv)


def test_the_leaderboard_carries_the_headroom_once_it_is_measured(tmp_path):
    from studies.benchmark import leaderboard

    assert leaderboard.report_headroom(tmp_path) == []          # no ceiling measured: no section
    headroom.main(_files(tmp_path, [[-15.0] * 4]))
    text = "\n".join(leaderboard.report_headroom(tmp_path))
    assert "## Headroom: against the planner's ceiling" in text
    assert "| toxicity | 4 | PPO-norm-long | +10.00 [" in text and "| 0.889 | 0.944 | 0.50 |" in text


def test_the_observation_only_ceiling_is_read_beside_the_full_one(tmp_path):
    """A ``<ceiling>_obs<K>.json`` beside the ceiling adds its table: observed - reference, full - observed and the
    gap the agent closes to it, on the same patients; other patients are refused."""
    from studies.benchmark import leaderboard

    argv = _files(tmp_path, [[-15.0] * 4])
    rec = lambda rets: [{"seed": s, "return": r} for s, r in zip(SEEDS, rets)]  # noqa: E731
    seen = {"command": "python -m studies.benchmark.ceiling --split test --n 4 --particles 8",
            "tasks": {"toxicity": {"reference": rec([-20.0, -22.0, -18.0, -20.0]),
                                   "planner": {"obs": {"budget": 16, "records": rec([-12.0, -13.0, -11.0, -12.0])}}}}}
    (tmp_path / "ceiling_obs8.json").write_text(json.dumps(seen))
    got = headroom.main(argv)["toxicity"]["observed"]
    assert got["observed_ceiling"] == pytest.approx(-12.0)
    assert got["observed_minus_reference"][0] == pytest.approx(8.0)
    assert got["full_minus_observed"][0] == pytest.approx(2.0)
    assert got["gap_closed_observed"] == pytest.approx(5 / 8)
    assert "what the agent's information allows" in (tmp_path / "headroom.md").read_text()
    assert "| toxicity | 4 | +8.00 [" in "\n".join(leaderboard.report_headroom(tmp_path))
    seen["tasks"]["toxicity"]["planner"]["obs"]["records"] = rec([-12.0] * 3)[:3]
    (tmp_path / "ceiling_obs8.json").write_text(json.dumps(seen))
    with pytest.raises(SystemExit, match="not the full ceiling's"):
        headroom.main(argv)
