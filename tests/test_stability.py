"""Every row of the stability study (scripts/stability.py) at CI size: the
verdict at dt = 0.01, at the guard's dt and with substeps is what the table
says (holds / refused / stops), never a failure."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import stability  # noqa: E402

CASES = stability.cases("small")


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_stability_row(name):
    make, steps = CASES[name]
    row = stability.run(name, make, steps)
    got = tuple(row[m].split(":")[0] for m in ("default", "guard", "substep"))
    assert got == stability.EXPECTED[name], row


def test_every_case_has_an_expected_verdict():
    assert set(CASES) == set(stability.EXPECTED)


@pytest.mark.slow
def test_soak_with_growth_keeps_the_box_area_and_the_triangulation():
    r = stability.soak(n0=256, steps=100_000, block=10_000)
    assert r["finite"] and r["valid"]
    assert r["max_rel_area_error"] < 1e-10
    assert r["rebuilds"] <= 2 and r["births"] > 100
    assert 200 < r["n_min"] <= r["n_max"] < 320
