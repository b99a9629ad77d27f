"""The reference set per lesion size: chosen on training patients only, checked on validation patients beside
the transferred reference and the best constant, resumable."""
from __future__ import annotations

import json

import pytest

from studies.tasks import size_reference as sr


def test_the_choice_uses_training_patients_and_the_check_validation_ones(tmp_path, monkeypatch):
    monkeypatch.setitem(sr.GRIDS, "toxicity", ({}, {"margin": 0.5}))
    argv = ["--tasks", "toxicity", "--sizes", "400", "--choose", "2", "--n", "2", "--out", str(tmp_path),
            "--runs", str(tmp_path / "runs")]
    args = sr.parse_args(argv)
    choose = sr.choice_runs(args)
    assert {tuple(r.config["seeds"]) for r in choose} == {tuple(sr.SPLITS["train"][:2])}
    assert [r.config["setting"] for r in choose] == [{}, {"margin": 0.5}]
    dump = sr.main(argv)["toxicity-n400"]
    means = dump["train_means"]
    assert set(means) == {"default", "margin0.5"}
    assert sr.tag(dump["chosen"]) == max(means, key=means.get)          # the best training mean
    valid = dump["valid"]
    assert [r["seed"] for r in valid["best_constant"]] == list(sr.SPLITS["valid"][:2])
    assert [r["seed"] for r in valid["transferred"]] == [r["seed"] for r in valid["chosen"]]
    md = (tmp_path / "size_reference.md").read_text()
    assert "| toxicity | 400 |" in md
    stamp = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")}
    assert sr.main(argv)["toxicity-n400"]["chosen"] == dump["chosen"]   # read back, nothing recomputed
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")} == stamp
    assert json.loads((tmp_path / "size_reference.json").read_text())["tasks"]["toxicity-n400"]


@pytest.mark.parametrize("argv,what", [(["--tasks", "easy"], "--tasks"), (["--sizes", "100"], "--sizes"),
                                       (["--sizes", "x"], "--sizes"), (["--choose", "0"], "--choose"),
                                       (["--n", "0"], "--n")])
def test_bad_arguments_are_refused(argv, what, capsys):
    with pytest.raises(SystemExit):
        sr.parse_args(argv)
    assert what in capsys.readouterr().err
