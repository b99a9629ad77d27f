"""The family choice behind the long runs (python -m studies.benchmark.choose_family): what it scores and when it
scores again."""
import json

import pytest

from studies.benchmark import choose_family
from tissue_env.sweep import ResultFileWarning


def _model(root, task, name, label, payload):
    d = root / task / name
    d.mkdir(parents=True)
    (d / "final.json").write_text(json.dumps({"task": task, "algo": label.split("-")[0], "label": label}))
    (d / "final.zip").write_bytes(payload)
    return d


def test_the_choice_is_among_stated_budget_families_and_a_retrained_model_is_scored_again(tmp_path, monkeypatch):
    """The long runs are what the choice is for: a long run that scores best is neither scored nor chosen
    (its label would name a family no one trains); self-play is scored, not chosen; a budget suffix is
    dropped (PPOx4 -> PPO).  A stored score is reused for the same final.zip and recomputed for a retrained
    one (the old score set aside), so a retrain can change the choice."""
    root = tmp_path / "models"
    value = {"PPO-norm": -5.0, "PPOx4": -4.0, "SelfPlayPPO": -1.0, "PPO-norm-long": 0.0}
    for label in value:
        _model(root, "toxicity", f"{label}_s0", label, label.encode())
    calls = []

    def fake(config, seed):
        calls.append(config["label"])
        assert config["split"] == "valid"
        return {"records": [{"return": value[config["label"]]}] * int(config["test"]), "seconds": 0.0}

    monkeypatch.setattr(choose_family, "evaluate_one", fake)
    argv = ["--models", str(root), "--out", str(tmp_path / "out"),
            "--runs", str(tmp_path / "out" / "family_choice_runs"), "--workers", "1", "--tasks", "toxicity",
            "--valid", "3"]
    js = choose_family.main(argv)
    assert sorted(calls) == ["PPO-norm", "PPOx4", "SelfPlayPPO"]
    assert js["chosen"] == {"toxicity": "PPO"}
    assert "PPO-norm-long" not in js["scores"]["toxicity"]

    calls.clear()
    assert choose_family.main(argv)["chosen"] == {"toxicity": "PPO"}
    assert calls == []                                   # same models: the stored scores stand

    (root / "toxicity" / "PPO-norm_s0" / "final.zip").write_bytes(b"retrained")
    value["PPO-norm"] = -2.0
    calls.clear()
    with pytest.warns(ResultFileWarning, match="model_sha"):
        js = choose_family.main(argv)
    assert calls == ["PPO-norm"]                         # only the retrained model is scored again
    assert js["chosen"] == {"toxicity": "PPO-norm"}
    assert list((tmp_path / "out" / "family_choice_runs").glob("toxicity-PPO-norm_s0-valid3.json.bad-*"))
