"""The state's declaration (state.py) and the kernels' codes (codes.py) are what the Tissue's bookkeeping loops
over: every declared array must be saved, copied and restored, and every status must have a way out."""
import numpy as np

from tissue_env.sim import CellType, Growth, Tissue, codes, driver, state


def _rows(t, name):
    kind = state.STATE[name][0]
    return getattr(t, "_" + name)[: state.rows(kind, t.n)]


def test_every_state_array_is_saved_copied_and_restored(tmp_path):
    t = Tissue.random(40, types=[CellType(p0=3.9, r0=0.05)], seed=1)
    t.growth = Growth(sampler="exact")
    t.step(30)
    path = tmp_path / "t.npz"
    t.save(path)
    with np.load(path) as z:
        assert set(z.files) - {"meta"} == set(state.STATE)
    for other in (t.copy(), Tissue.load(path)):
        for name in state.STATE:
            np.testing.assert_array_equal(_rows(other, name), _rows(t, name), err_msg=name)
            assert getattr(other, "_" + name).dtype == state.STATE[name][2]
    before = {k: v.copy() for k, v in state.arrays(t, t.n).items()}
    snap = t._snapshot()
    t.step(20)
    assert t.n != len(before["pos"]) or not np.array_equal(before["pos"], _rows(t, "pos"))  # the step moved it
    t._restore(snap)
    for name in state.STATE:
        np.testing.assert_array_equal(_rows(t, name), before[name], err_msg=name)


def test_records_are_views_of_the_tissue_arrays_after_growth():
    t = Tissue.random(30, types=[CellType(p0=3.9, r0=0.3)], seed=2)
    t.growth = Growth(sampler="exact")
    cap0 = t._cap
    t.step(400)                       # grows past its first capacity: the arrays are reallocated
    assert t._cap > cap0
    rec, geo, work = t._records
    for name in state.STATE:
        assert getattr(rec, name) is getattr(t, "_" + name)
    for name in state.GEOMETRY:
        assert getattr(geo, name) is getattr(t, "_" + name)
    for name in state.SCRATCH:
        assert getattr(work, name) is getattr(t, "_" + name)


def test_codes_are_distinct_and_every_status_is_handled():
    named = {k: v for k, v in vars(codes).items() if k.isupper() and k.lower() in codes.STATUS.values()}
    assert len(named) == len(codes.STATUS) and set(named.values()) == set(codes.STATUS)
    assert set(driver.ON_STATUS) == set(codes.STATUS)
    assert {a for a in driver.ON_STATUS.values()} == {"go", "rebuild", "keep", "undo"}
    assert all(driver.ON_STATUS[s] != "keep" or s in driver.KIND for s in codes.STATUS)
    slots = [v for k, v in vars(codes).items() if k.startswith("C_")]
    assert sorted(slots) == list(range(codes.N_COUNTS))
    assert set(codes.COUNTED) <= set(slots) and len(set(codes.COUNTED.values())) == len(codes.COUNTED)
    reasons = [v for k, v in vars(codes).items() if k.startswith("R_")]
    assert len(set(reasons)) == len(reasons) and all(r in codes.REASONS for r in reasons)
    assert all(codes.is_event_reason(codes.EVENT_REASON + r) for r in (codes.R_UNKNOWN, codes.R_NONCONVEX,
                                                                          codes.R_FLIP_BUDGET, codes.R_INVERTED))
    assert not any(codes.is_event_reason(r) for r in reasons)
