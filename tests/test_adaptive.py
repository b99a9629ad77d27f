"""Adaptive step control and the tracked repair: the issue's rebuild storms relax; normal settings are bitwise
unchanged.

The four storm cases below each stopped with a "rebuild storm" before the adaptive rescue existed, and needed it
(stats["adaptive_steps"] > 0) until the Delaunay repair of a move that inverts a triangle was tracked along the
move (dynamics.tracked_repair, issue 24.1): they now run on that repair alone, with or without adaptive control,
with no refined step and no global rebuild.  The adaptive rescue stays as the last resort before a rebuild.
"""
import warnings

import numpy as np
import pytest

from tissue_env.sim import CellType, Growth, Tissue


def clustered():
    """60 cells in one 3 x 3 corner of a 10 x 10 box."""
    rng = np.random.default_rng(0)
    return Tissue.from_positions(rng.uniform(0, 3, (60, 2)), 10.0, seed=0)


def mixture():
    return Tissue.random(100, types=[CellType(a0=0.2), CellType(a0=5.0)], fractions=[0.5, 0.5], seed=0)


def turnover():
    t = Tissue.random(100, types=[CellType(r0=2.0, lam=5.0)], seed=1)
    t.growth = Growth()
    return t


def liquid():
    """The paper's liquid preset with turnover and the Bernoulli sampler (a soak failed at step 13,500)."""
    t = Tissue.random(100, types=[CellType(p0=4.0, r0=0.3)], seed=0)
    t.growth = Growth(sampler="bernoulli")
    return t


# (build, steps, substep): each stopped with "rebuild storm" before this step count without adaptive control,
# before the tracked repair
STORMS = {"clustered": (clustered, 500, True), "mixture": (mixture, 100, True), "turnover": (turnover, 2000, True),
          "liquid": (liquid, 2000, False)}


def _run(t, steps, substep):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # GuardWarning / RateWarning: these starts are stiff on purpose
        for _ in range(steps // 100):
            t.step(100, 0.01, substep=substep)
    return t


@pytest.mark.parametrize("case", sorted(STORMS))
def test_storm_case_relaxes_on_the_tracked_repair(case):
    build, steps, substep = STORMS[case]
    old = build()
    old.adaptive = False
    _run(old, steps, substep)  # no storm, even without the adaptive rescue
    t = build()
    e0 = t.energy()
    _run(t, steps, substep)
    st = t.stats
    assert st.get("tracked_steps", 0) > 0   # moves that inverted a triangle were repaired along the move ...
    assert "adaptive_steps" not in st       # ... so the rescue never ran
    assert st["rebuilds"] <= 20             # ... instead of > 50 global rebuilds
    assert np.array_equal(old.positions, t.positions) and old.stats == st
    a = t.areas()
    box = t.box
    assert np.all(np.isfinite(a)) and np.all(a > 0) and abs(a.sum() - box[0] * box[1]) < 1e-8 * box[0] * box[1]
    fresh = Tissue.from_positions(t.positions, box, t.cell_types, t.types)
    assert np.allclose(fresh.areas(), a, rtol=1e-9)  # the kept triangulation is the true Delaunay one
    if t.growth is None:
        assert t.energy() < e0  # relaxed


def test_clustered_start_spreads_out():
    t = _run(clustered(), 500, True)
    a = t.areas()
    a0 = clustered().areas()
    assert a.max() / a.min() < 0.5 * a0.max() / a0.min()


NORMAL = {
    "solid": lambda: Tissue.random(100, types=[CellType(p0=3.6)], seed=0),
    "fluid": lambda: Tissue.random(100, types=[CellType(p0=4.0)], seed=1),
    "mixture": lambda: Tissue.random(100, types=[CellType(), CellType(a0=0.9, p0=3.5, K=2.5, gamma=0.4, v0=0.1)],
                                     fractions=[0.5, 0.5], seed=2),
}


def _growing():
    t = Tissue.random(80, types=[CellType(p0=3.9, r0=0.1)], seed=3)
    t.growth = Growth(sampler="exact")
    return t


NORMAL["growth"] = _growing


@pytest.mark.parametrize("case", sorted(NORMAL))
def test_adaptive_control_is_a_no_op_at_normal_settings(case):
    """Bitwise the same trajectory with and without it; it never runs when moves are small."""
    a, b = NORMAL[case](), NORMAL[case]()
    b.adaptive = False
    a.step(1500)
    b.step(1500)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.polarities, b.polarities)
    assert a.n == b.n and np.array_equal(a.cell_types, b.cell_types)
    assert "adaptive_steps" not in a.stats
    assert a.stats == b.stats
    if case == "growth":  # moves inverted triangles (the path to the rescue), none needed the rescue
        assert a.stats["tracked_steps"] > 0


def test_adaptive_flag_is_validated_and_copied():
    t = Tissue.random(16, seed=0)
    with pytest.raises(ValueError, match="adaptive"):
        t.adaptive = 1
    t.adaptive = False
    assert t.copy().adaptive is False
