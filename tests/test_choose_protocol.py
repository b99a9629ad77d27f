"""The protocol's agent per task (python -m studies.benchmark.choose_protocol): the long runs or the residual
agents, whichever scores higher on all the validation patients; and the tables that follow that choice."""
import json
from pathlib import Path

import pytest

from studies.benchmark import choose_protocol, headroom
from tissue_env.evaluation import VALID_SEEDS


def _model(root, task, name, label, payload, selected=None):
    d = root / task / name
    d.mkdir(parents=True)
    meta = {"task": task, "algo": "PPO", "label": label, "seed": int(name.rsplit("_s", 1)[1])}
    if selected is not None:
        meta["selected"] = selected
    (d / "final.json").write_text(json.dumps(meta))
    (d / "final.zip").write_bytes(payload)
    return d


def _rescored(steps, mean, seeds=(VALID_SEEDS[0], VALID_SEEDS[-1])):
    return {"steps": steps, "rescore_seeds": list(seeds),
            "rescored": [{"steps": steps + 1, "mean": 99.0}, {"steps": steps, "mean": mean}]}


def test_the_choice_reads_stored_scores_evaluates_the_rest_and_takes_the_higher_mean(tmp_path, monkeypatch):
    """A model whose final.json scored its kept checkpoint on all the validation patients is read (the entry at
    the kept steps, not another); one without (or scored on other patients) is evaluated on the validation
    split, a residual model as a residual agent; the higher mean over seeds wins; other families' long runs
    and stated-budget runs are not candidates."""
    zoo, res = tmp_path / "zoo", tmp_path / "res"
    _model(zoo, "toxicity", "PPO-norm-long_s0", "PPO-norm-long", b"a", _rescored(100, -4.0))
    _model(zoo, "toxicity", "PPO-norm-long_s1", "PPO-norm-long", b"b", {"steps": 50})        # no rescoring
    _model(zoo, "toxicity", "SAC-long_s0", "SAC-long", b"c", _rescored(10, 0.0))            # not the family
    _model(zoo, "toxicity", "PPO-norm_s0", "PPO-norm", b"d", _rescored(10, 0.0))            # stated budget
    _model(res, "toxicity", "PPO-norm-residual_s0", "PPO-norm-residual", b"e",
           dict(_rescored(0, -2.5), rescore_replicates=4))
    _model(res, "toxicity", "PPO-norm-residual_s1", "PPO-norm-residual", b"f", _rescored(0, -9.0, (1, 2)))
    (tmp_path / "family.json").write_text(json.dumps({"chosen": {"toxicity": "PPO-norm"}}))
    calls = []

    def fake(config, seed):
        calls.append((config["agent"], config.get("residual", False), config["split"], config["test"]))
        assert config["n_envs"] is None              # one episode at a time, as the stored scores were
        value = {"PPO-norm-long_s1": -2.0, "PPO-norm-residual_s1": -3.0}[config["agent"]]
        return {"records": [{"return": value}] * int(config["test"]), "seconds": 0.0}

    monkeypatch.setattr(choose_protocol, "evaluate_one", fake)
    argv = ["--models", str(zoo), "--residual", str(res), "--family-choice", str(tmp_path / "family.json"),
            "--tasks", "toxicity", "--out", str(tmp_path), "--runs", str(tmp_path / "runs"), "--workers", "1"]
    js = choose_protocol.main(argv)
    assert sorted(calls) == [("PPO-norm-long_s1", False, "valid", len(VALID_SEEDS)),
                             ("PPO-norm-residual_s1", True, "valid", len(VALID_SEEDS))]
    sc = js["scores"]["toxicity"]
    assert set(sc) == {"PPO-norm-long", "PPO-norm-residual"}
    assert sc["PPO-norm-long"]["per_seed"] == [-4.0, -2.0] and sc["PPO-norm-long"]["mean"] == pytest.approx(-3.0)
    assert sc["PPO-norm-residual"]["per_seed"] == [-2.5, -3.0]
    assert sc["PPO-norm-residual"]["source"] == ["final.json (4 replicates)", "evaluated"]
    assert sc["PPO-norm-long"]["source"] == ["final.json", "evaluated"]
    assert js["chosen"] == {"toxicity": "PPO-norm-residual"}
    assert json.loads((tmp_path / "protocol_choice.json").read_text())["chosen"] == js["chosen"]
    assert "**chosen**" in (tmp_path / "protocol_choice.md").read_text()


def test_the_choice_refuses_a_missing_family_choice_naming_the_file(tmp_path):
    with pytest.raises(SystemExit, match="nowhere.json"):
        choose_protocol.main(["--family-choice", str(tmp_path / "nowhere.json"), "--out", str(tmp_path)])


def test_the_headline_and_the_headroom_follow_the_protocol_choice(tmp_path):
    """Where the protocol chose the residual agents the headline shows their row, not the long runs'; the
    headroom pairs the ceiling with the chosen agent's records."""
    from studies.benchmark.leaderboard import headline

    def row(agent, mean, ref_lo=-1.0):
        return {"task": "toxicity", "agent": agent, "mean": mean, "return": f"{mean:.1f}", "paired": "+1",
                "paired_lo": 1.0, "minus_reference": "+0.5", "ref_lo": ref_lo}

    rows = [row(a, -100.0) for a in ("no_therapy", "best_constant", "reference")]
    rows += [row("PPO-norm-long (mean of 5 seeds)", -2.0), row("PPO-norm-residual (mean of 3 seeds)", -2.7, 0.1)]
    tox = "\n".join(headline(rows, ["toxicity"], {"toxicity": "PPO-norm-residual"}))
    assert "PPO-norm-residual (3 seeds) -2.7" in tox and "PPO-norm-long" not in tox
    assert "+0.5 **beats**" in tox                     # above the reference, paired: said
    assert "PPO-norm-long (5 seeds) -2.0" in "\n".join(headline(rows, ["toxicity"]))

    seeds = [100_000, 100_001]
    runs = tmp_path / "lb"
    runs.mkdir()
    for key, rets in {"toxicity-no_therapy-n100": [-100.0, -100.0], "toxicity-PPO-norm-long_s0-n100": [-50.0] * 2,
                      "toxicity-PPO-norm-residual_s0-n100": [-12.0, -14.0]}.items():
        recs = [{"seed": s, "return": r} for s, r in zip(seeds, rets)]
        (runs / f"{key}.json").write_text(json.dumps({"ok": True, "result": {"records": recs}}))
    rec = lambda rets: [{"seed": s, "return": r} for s, r in zip(seeds, rets)]  # noqa: E731
    (tmp_path / "ceiling.json").write_text(json.dumps({"command": "c", "tasks": {"toxicity": {
        "reference": rec([-20.0, -21.0]), "planner": {"p": {"budget": 8, "records": rec([-10.0, -10.0])}}}}}))
    (tmp_path / "family_choice.json").write_text(json.dumps({"chosen": {"toxicity": "PPO-norm"}}))
    argv = ["--ceiling", str(tmp_path / "ceiling.json"), "--leaderboard-runs", str(runs),
            "--family-choice", str(tmp_path / "family_choice.json"), "--out", str(tmp_path)]
    assert headroom.main(argv)["toxicity"]["agent"] == pytest.approx(-50.0)   # no protocol choice: long runs
    (tmp_path / "protocol_choice.json").write_text(json.dumps({"chosen": {"toxicity": "PPO-norm-residual"}}))
    got = headroom.main(argv)["toxicity"]
    assert got["agent"] == pytest.approx(-13.0) and got["agent_family"] == "PPO-norm-residual"


def test_the_leaderboard_scores_a_residual_agent_as_the_residual_study_does():
    """The leaderboard plans every residual model as a trained row (flagged, so it is loaded as a residual
    agent) only when given their folder, and its evaluation of one is the residual study's, episode for
    episode (one validation patient)."""
    from agents.residual import load_residual
    from studies.benchmark.leaderboard import evaluate_one, runs
    from tissue_env.evaluation import evaluate

    plan = runs(["toxicity"], 1, "results", "models/zoo", False, "models/residual")
    res = [r for r in plan if r.config.get("residual")]
    kept = sorted(d.name for d in Path("models/residual/toxicity").iterdir() if (d / "final.zip").exists())
    assert kept and sorted(r.config["agent"] for r in res) == kept
    assert not any(r.config.get("residual") for r in runs(["toxicity"], 1, "results", "models/zoo", False))
    cfg = dict(res[0].config, split="valid")
    got = evaluate_one(cfg, 0)["records"]
    want = evaluate(load_residual(cfg["model"]), "tissue_env/TherapyToxicity-v0", [VALID_SEEDS[0]])
    assert [r["return"] for r in got] == [r["return"] for r in want]


def test_the_choice_on_fresh_replicates_evaluates_every_model_on_them(tmp_path, monkeypatch):
    """With --replicates R --first-replicate F no stored score is read (it rode the luck its checkpoint was
    chosen on): every candidate's model is evaluated on replicates F..F+R-1 of the validation patients, and the
    table and JSON say which."""
    zoo, res = tmp_path / "zoo", tmp_path / "res"
    _model(zoo, "toxicity", "PPO-norm-long_s0", "PPO-norm-long", b"a", _rescored(100, 5.0))
    _model(res, "toxicity", "PPO-norm-residual_s0", "PPO-norm-residual", b"e",
           dict(_rescored(0, -2.5), rescore_replicates=4))
    (tmp_path / "family.json").write_text(json.dumps({"chosen": {"toxicity": "PPO-norm"}}))
    calls = []

    def fake(config, seed):
        calls.append((config["agent"], config["replicates"], config["first_replicate"], config["n_envs"]))
        value = {"PPO-norm-long_s0": -4.0, "PPO-norm-residual_s0": -3.0}[config["agent"]]
        return {"records": [{"return": value}] * (2 * int(config["test"])), "seconds": 0.0}

    monkeypatch.setattr(choose_protocol, "evaluate_one", fake)
    argv = ["--models", str(zoo), "--residual", str(res), "--family-choice", str(tmp_path / "family.json"),
            "--tasks", "toxicity", "--out", str(tmp_path), "--runs", str(tmp_path / "runs"), "--workers", "1",
            "--replicates", "2", "--first-replicate", "4"]
    js = choose_protocol.main(argv)
    assert sorted(calls) == [("PPO-norm-long_s0", 2, 4, None), ("PPO-norm-residual_s0", 2, 4, None)]
    assert js["chosen"] == {"toxicity": "PPO-norm-residual"} and js["replicates"] == [4, 5]
    assert js["scores"]["toxicity"]["PPO-norm-long"]["source"] == ["evaluated (replicates 4-5)"]
    assert "replicates 4-5 of every patient" in (tmp_path / "protocol_choice.md").read_text()
    for bad in (["--replicates", "0"], ["--first-replicate", "-1"]):
        with pytest.raises(SystemExit):
            choose_protocol.parse_args(bad)


def test_evaluate_one_plays_the_replicates_a_config_names():
    from studies.benchmark.leaderboard import evaluate_one
    from tissue_env.evaluation import VALID_SEEDS as V

    recs = evaluate_one({"task": "toxicity", "agent": "reference", "test": 2, "split": "valid", "results": "results",
                         "replicates": 2, "first_replicate": 3}, 0)["records"]
    assert [(r["seed"], r["replicate"]) for r in recs] == [(V[0], 3), (V[0], 4), (V[1], 3), (V[1], 4)]
