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
    md = (tmp_path / "size_reference_n400.md").read_text()
    assert "| toxicity | 400 |" in md
    stamp = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")}
    assert sr.main(argv)["toxicity-n400"]["chosen"] == dump["chosen"]   # read back, nothing recomputed
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")} == stamp
    assert json.loads((tmp_path / "size_reference_n400.json").read_text())["tasks"]["toxicity-n400"]


@pytest.mark.parametrize("argv,what", [(["--tasks", "easy"], "--tasks"), (["--sizes", "100"], "--sizes"),
                                       (["--sizes", "x"], "--sizes"), (["--choose", "0"], "--choose"),
                                       (["--n", "0"], "--n")])
def test_bad_arguments_are_refused(argv, what, capsys):
    with pytest.raises(SystemExit):
        sr.parse_args(argv)
    assert what in capsys.readouterr().err


def test_the_size_constant_is_set_on_training_and_validation_patients_then_carded_on_test(tmp_path,
                                                                                          monkeypatch):
    """--constants: the grid on the training patients, its --top best on the validation patients, the best
    mean there is the size's constant; --test: the choices then run on test patients, none chosen there."""
    from studies.tasks import discrimination

    monkeypatch.setitem(sr.GRIDS, "toxicity", ({},))
    monkeypatch.setattr(discrimination, "levels_for", lambda k: 3)          # doses 0, 0.5, 1
    argv = ["--tasks", "toxicity", "--sizes", "400", "--choose", "2", "--n", "2", "--constants", "--top", "2",
            "--test", "2", "--out", str(tmp_path), "--runs", str(tmp_path / "runs")]
    args = sr.parse_args(argv)
    grid = sr.constant_runs(args)
    assert [r.config["doses"] for r in grid] == [[0.0], [0.5], [1.0]]
    assert {tuple(r.config["seeds"]) for r in grid} == {tuple(sr.SPLITS["train"][:2])}
    dump = sr.main(argv)["toxicity-n400"]
    runs = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*.json")}
    train = {tuple(r["config"]["doses"]): float(sum(x["return"] for x in r["result"]["records"]))
             for k, r in runs.items() if "-train2-constant" in k}
    top = sorted(train, key=lambda d: -train[d])[:2]
    assert [tuple(d) for d in dump["top_constants"]] == top                 # the grid's best on training patients
    valid = {tuple(d): sum(x["return"] for x in runs[f"toxicity-n400-valid2-{sr.dose_tag(d)}"]["result"]
                           ["records"]) for d in top}
    assert tuple(dump["size_constant"]) == max(top, key=lambda d: valid[d])  # the best of those on validation
    assert [r["seed"] for r in dump["valid"]["size_constant"]] == list(sr.SPLITS["valid"][:2])
    assert [r["seed"] for r in dump["test"]["size_constant"]] == list(sr.SPLITS["test"][:2])
    on_test = {k.split("-test2-", 1)[1] for k in runs if "-test2-constant" in k}
    assert on_test == {sr.dose_tag(dump["size_constant"]), sr.dose_tag(sr.best_constant("toxicity"))}  # no other
    md = (tmp_path / "size_reference_n400.md").read_text()
    assert "chosen - size constant" in md and "on the first 2 test patients" in md


def test_a_shortlist_cuts_the_grid_at_1600_to_the_best_at_400_on_the_same_training_patients(monkeypatch,
                                                                                             capsys):
    """--shortlist K: the 1,600-cell grid is the K best of the 400-cell one (training patients, best first);
    a grid of K points or fewer, or a size without a smaller one, is run whole."""
    from studies.tasks import discrimination

    monkeypatch.setattr(discrimination, "levels_for", lambda k: 3)          # doses 0, 0.5, 1
    args = sr.parse_args(["--tasks", "toxicity", "--sizes", "1600", "--choose", "2", "--constants",
                          "--shortlist", "2", "--top", "1"])
    src = sr.source_runs(args)
    assert [(r.config["n0"], r.config["doses"]) for r in src] == [(400, [0.0]), (400, [0.5]), (400, [1.0])]
    with pytest.raises(ValueError, match="toxicity at 1600"):
        sr.constant_runs(args)
    score = {0.0: -3.0, 0.5: -1.0, 1.0: -2.0}
    res = {r.key: {"ok": True, "result": {"records": [{"return": score[r.config["doses"][0]]}] * 2}} for r in src}
    cut = sr.constant_runs(args, res)
    assert [(r.config["n0"], r.config["doses"]) for r in cut] == [(1600, [0.5]), (1600, [1.0])]
    assert {tuple(r.config["seeds"]) for r in cut} == {tuple(sr.SPLITS["train"][:2])}
    whole = sr.parse_args(["--tasks", "toxicity", "--sizes", "1600", "--constants", "--shortlist", "3", "--top", "1"])
    assert sr.source_runs(whole) == [] and len(sr.constant_runs(whole)) == 3
    small = sr.parse_args(["--tasks", "toxicity", "--sizes", "400", "--constants", "--shortlist", "2", "--top", "1"])
    assert sr.source_runs(small) == [] and len(sr.constant_runs(small)) == 3
    with pytest.raises(SystemExit):
        sr.parse_args(["--constants", "--shortlist", "2", "--top", "5"])
    assert "--shortlist" in capsys.readouterr().err
