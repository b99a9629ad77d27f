"""Every row of the stability study (studies/numerics/stability.py) at CI
size: the verdict at dt = 0.01, at the guard's dt and with substeps is what
the table says (holds / refused / stops), never a failure."""
import pytest

from studies.numerics import stability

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


def test_a_call_that_stiffens_past_the_guard_warns():
    import warnings

    from tissue_env.sim import GuardWarning

    t = stability.random_tissue(64, p0=5.0)  # starts below the guard's bound, ends far above it
    assert t.max_stable_dt() > 0.01
    with pytest.warns(GuardWarning, match="stiffened during this call"):
        t.step(300, 0.01)
    t = stability.random_tissue(64, p0=5.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t.step(300, 0.01, substep=True)  # re-checks the guard every GUARD_EVERY steps instead


def test_a_rebuild_storm_stops_with_the_tissue_as_before(monkeypatch):
    """The driver's last resort.  p0 = 6 with the adaptive rescue off stormed until the tracked repair (issue
    24.1), which no case of the study does now; so the kernel is made to report a failed repair after every
    step (a flip of a non-convex quad), as a degenerate geometry would."""
    from tissue_env.sim import SimulationError, codes, driver

    real = driver.run_steps

    def failing(n_steps, key, step0, n, table, cfg, state, geom, work, par, growth):
        s, st, cell, n = real(1, key, step0, n, table, cfg, state, geom, work, par, growth)
        if st == codes.OK:
            work.counts[codes.C_REASON] = codes.R_NONCONVEX
            st = codes.NEED_REBUILD
        return s, st, cell, n

    monkeypatch.setattr(driver, "run_steps", failing)
    t = stability.random_tissue(64, p0=6.0)
    before = t.positions
    with pytest.raises(SimulationError, match="rebuild storm") as e:
        t.step(300, 0.01, substep=True)
    assert e.value.kind == "rebuild" and (t.positions == before).all()
