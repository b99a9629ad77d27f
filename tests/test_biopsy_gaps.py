"""The biopsy-gap diagnostic behind the hidden-phenotype reference's ``skip`` (studies.tasks.biopsy_gaps)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from studies.tasks import biopsy_gaps as bg
from tissue_env.evaluation import TRAIN_SEEDS


def test_the_gaps_are_the_agents_own_readings_on_training_patients(tmp_path):
    got = bg.main(["--sizes", "100", "--n", "2", "--biopsies", "2", "--steps", "2", "--valid", "1",
                   "--out", str(tmp_path)])
    pats = got[100]
    assert [p["seed"] for p in pats] == [int(s) for s in TRAIN_SEEDS[:2]]
    for p in pats:
        assert p["variant"] in ("a0", "p0") and len(p["biopsies"]) == 2 and len(p["exact"]) == 3
        steps = [t for t, _ in p["biopsies"]]
        assert steps[1] - steps[0] == 5            # one biopsy every 5 control steps (Biopsy.every)
    # each reading counts the patients it calls right, against the patient's own variant
    right, read = bg.calls(pats, 1, 0.0)
    assert read == 2 and right == sum((p["biopsies"][1][1] < 0.0) == (p["variant"] == "a0") for p in pats)
    dump = json.loads((tmp_path / "biopsy_gaps.json").read_text())
    assert dump["patients"]["100"][0]["biopsies"] == [list(x) for x in pats[0]["biopsies"]]
    md = (tmp_path / "biopsy_gaps.md").read_text()
    assert any(f"| 100 | {p['variant']} |" in md for p in pats)
    # the return check runs both readings on validation patients, never training or test ones
    from tissue_env.evaluation import SPLITS

    for recs in dump["valid_check"].values():
        assert [r["seed"] for r in recs] == [int(SPLITS["valid"][0])]
    assert "validation patients" in md


def test_the_exact_gap_is_the_mutants_mean_area_minus_the_residents():
    class T:
        cell_types = np.array([0, 0, 1, 1, 1])

        def areas(self):
            return np.array([1.0, 1.2, 0.8, 0.9, 1.0])

    assert bg.exact_gap(T()) == pytest.approx(0.9 - 1.1)
    T.cell_types = np.zeros(5, int)
    assert np.isnan(bg.exact_gap(T()))


@pytest.mark.parametrize("argv,what", [(["--sizes", "200"], "--sizes"), (["--sizes", "x"], "--sizes"),
                                       (["--n", "0"], "--n"), (["--biopsies", "1"], "--biopsies"),
                                       (["--cuts", "a"], "--cuts")])
def test_bad_arguments_are_refused(argv, what, capsys):
    with pytest.raises(SystemExit):
        bg.parse_args(argv)
    assert what in capsys.readouterr().err
