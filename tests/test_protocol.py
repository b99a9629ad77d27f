"""The benchmark's protocol tools (issue 36): the fidelity study's paired comparisons and the discrimination
report rendered again from its measurements."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _recs(returns, seeds=None):
    return [{"seed": s, "return": r} for s, r in zip(seeds or range(len(returns)), returns)]


def test_change_of_advantage_is_a_difference_of_paired_differences():
    from studies.tasks.fidelity import change_of_advantage

    a_ref, b_ref = _recs([10, 12, 14, 16]), _recs([0, 1, 2, 3])
    a_lv, b_lv = _recs([11, 12, 15, 16]), _recs([0, 1, 2, 3])
    iv = change_of_advantage(a_lv, b_lv, a_ref, b_ref)
    assert iv.n == 4 and iv.mean == pytest.approx(0.5)                   # (1 + 0 + 1 + 0) / 4
    same = change_of_advantage(a_ref, b_ref, a_ref, b_ref)
    assert same.mean == 0 and same.lo == same.hi == 0
    # only the seeds all four share count
    part = change_of_advantage(_recs([11, 12], [0, 1]), b_lv, a_ref, b_ref)
    assert part.n == 2
    with pytest.raises(ValueError, match="share no seed"):
        change_of_advantage(_recs([1], [99]), b_lv, a_ref, b_ref)


def test_ranking_reads_the_interval_against_zero():
    from studies.tasks.fidelity import ranking
    from tissue_env.evaluation import Interval

    assert ranking(Interval(1.0, 0.2, 1.8, 10)) == "better"
    assert ranking(Interval(-1.0, -1.8, -0.2, 10)) == "worse"
    assert ranking(Interval(0.1, -0.5, 0.7, 10)) == "not told apart"


def test_fidelity_study_defaults_to_validation_patients_and_bounds_n():
    from studies.tasks.fidelity import parse_args

    args = parse_args([])
    assert args.split == "valid" and args.n == 100
    with pytest.raises(SystemExit):
        parse_args(["--n", "101"])
    with pytest.raises(SystemExit):
        parse_args(["--split", "test2"])       # the fresh test set chooses nothing


def test_discrimination_renders_again_from_its_json(tmp_path):
    """--render runs no episode: the table is the json's, the Command line the rows' own, the cards today's."""
    from studies.tasks import discrimination
    from tissue_env.envs.tasks import TASK_CARDS

    shutil.copy(ROOT / "results" / "discrimination.json", tmp_path / "discrimination.json")
    before = (tmp_path / "discrimination.json").read_bytes()
    discrimination.main(["--render", "--out", str(tmp_path)])
    text = (tmp_path / "discrimination.md").read_text()
    saved = json.loads(before)
    assert (tmp_path / "discrimination.json").read_bytes() == before
    assert f"Command: `{discrimination.measured_command(saved, '-')}`" in text
    assert "Rendered again from results/discrimination.json" in text
    assert TASK_CARDS["collateral"].tradeoff in text
    for name, v in saved.items():
        assert v["row"]["paired"] in text, name


def test_render_refuses_without_measurements(tmp_path):
    from studies.tasks import discrimination

    with pytest.raises(SystemExit, match="no .* to render"):
        discrimination.main(["--render", "--out", str(tmp_path)])
