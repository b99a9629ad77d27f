"""The Delaunay repair flips about as often as the neighbours really change (issue 24, point 1).

Before the tracked repair, a move that inverted one triangle made the step be redone as 2, 4, ..., 1024
substeps (then up to 20,000 adaptive ones), each repaired, and edges at their flip point flipped back and forth
at every substep: 3-6,000x the real changes at p0 >= 4.6 (results/flip_cycling_before.md).

The bound asserted: flips per step <= RATIO * k * real changes per step, summed over the measured calls, with k
the substeps per step that the guard chose (stats["steps"] per call; 1 or 2 here).  Why k: each substep needs its
own repair (its forces need the Delaunay triangulation at its start), and an edge held at a 4-fold Voronoi
vertex (the perimeter term's one-sided force can hold it there) flips at every substep and back, which the
step-to-step count misses.  Why RATIO = 3: repair by repair the flips are 1.0-1.2x the edges that differ between
from-scratch triangulations (test_each_repair_flips_about_the_real_changes asserts <= 1.5x); the rest is slack
for those flip-and-back edges.  Real changes are counted as in python -m studies.numerics.flip_cycling.
"""
import time
import warnings

import numpy as np
import pytest

from tissue_env.sim import CellType, SimulationError, Tissue
from tissue_env.sim import triangulation as tg

RATIO = 3.0
N = 150


def fresh_edges(t):
    tri, off, _adj, _cc, _ = tg.build(t.positions, *t.box)
    return {(i, j, dx, dy) for i, j, dx, dy in tg.edge_set(tri, off, len(tri))}


def _wrapped(e, t):
    """Edges as cell pairs (the image offsets change when a cell is wrapped into the box)."""
    pairs = {(i, j) for i, j, _dx, _dy in e}
    return pairs if len(pairs) == len(e) else e


def measure(t, calls, dt=0.01, substep=True):
    flips = real = work = 0
    e0 = _wrapped(fresh_edges(t), t)
    for _ in range(calls):
        s0 = dict(t.stats_view())
        t.step(1, dt, substep=substep)
        s1 = t.stats_view()
        e1 = _wrapped(fresh_edges(t), t)
        r = len(e0 ^ e1) // 2
        flips += s1["flips"] - s0["flips"]
        real += r
        work += (s1["steps"] - s0["steps"]) * r
        e0 = e1
    return flips, real, work


@pytest.mark.parametrize("v0", [0.05, 0.3, 1.0])
@pytest.mark.parametrize("p0", [4.4, 4.6, 5.0, 5.2, 5.5])
def test_flips_per_step_stay_near_the_real_changes(p0, v0):
    t = Tissue.random(N, types=[CellType(p0=p0, v0=v0)], seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t.step(50, 0.01, substep=True)
        flips, real, work = measure(t, 10)
    assert real > 0
    assert flips <= RATIO * work, f"{flips} flips for {real} real changes ({work} counting substeps)"


def test_each_repair_flips_about_the_real_changes():
    """At one repair per call (a dt under the guard, no substeps), flips ~ real changes, at the worst setting."""
    t = Tissue.random(N, types=[CellType(p0=5.5, v0=0.3)], seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t.step(40, 0.01, substep=True)
    dt = 0.5 * t.max_stable_dt()
    flips, real, _ = measure(t, 20, dt=dt, substep=False)
    assert 0 < real <= flips <= 1.5 * real
    assert t.stats["refined_steps"] == 0 and t.stats["rebuilds"] == 0


def test_flip_budget_raises_a_clear_error_and_undoes_the_call():
    t = Tissue.random(N, types=[CellType(p0=5.0, v0=0.3)], seed=0)
    t.step(20, 0.01, substep=True)
    before = t.positions.copy(), t.time_steps, t.stats
    t.flip_budget = 3
    with pytest.raises(SimulationError, match=r"flipped more than 3 edges in one step") as e:
        t.step(50, 0.01, substep=True)
    err = e.value
    assert err.kind == "flips" and err.bound == "<= 3 flips per step" and 0 <= err.cell < t.n
    assert "between cells" in str(err) and "tissue step" in str(err)
    assert np.array_equal(t.positions, before[0]) and t.time_steps == before[1] and t.stats == before[2]
    t.flip_budget = None  # the default budget: the same call runs
    t.step(50, 0.01, substep=True)
    with pytest.raises(ValueError, match="flip_budget"):
        t.flip_budget = 0
    t.flip_budget = 7
    assert t.copy().flip_budget == 7


def test_resistance_task_at_the_issue_configuration_steps_quickly():
    """Issue 24.1: at seed 7 with zero dose this configuration spent 15-28 s and 2e7 flips on its third control
    step, then ended as "error".  Its first four control steps now take well under a second each."""
    from tissue_env.envs import TherapyEnv, Variation, preset

    b = preset("resistance")
    env = TherapyEnv(preset("resistance", variation=Variation(variants=b.variation.variants, spread=0.3465)))
    env.reset(seed=7)
    a = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    w = time.perf_counter()
    for _ in range(4):
        _obs, _r, term, trunc, info = env.step(a)
        assert info["reason"] == "running" and not (term or trunc)
    assert info["flips"] < 1_000_000, info["flips"]  # 2e7 before
    assert time.perf_counter() - w < 20.0  # generous for a loaded machine: ~0.2 s idle


def test_how_steps_are_split_into_calls():
    """docs/simulator.md: without substeps, splitting a run into calls is bitwise neutral; with substep=True the
    guard picks the substeps per step at each call's start (and every 200 steps within a call) from the geometry
    then, so a run is the sequence of those choices: a split that changes them changes the trajectory (issue 24.1:
    at p0 = 5.5 twenty step(1) calls took 1 or 2 substeps where one step(40) call took 1 throughout)."""
    def make():
        return Tissue.random(N, types=[CellType(p0=5.5, v0=0.3)], seed=0)

    a, b = make(), make()
    dt = 0.2 * a.max_stable_dt()  # under the guard all along
    a.step(40, dt)
    for _ in range(40):
        b.step(1, dt)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.polarities, b.polarities)
    assert a.stats == b.stats
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c, d = make(), make()
        c.step(40, 0.01, substep=True)
        ks = []
        for _ in range(40):
            s0 = d.time_steps
            d.step(1, 0.01, substep=True)
            ks.append(d.time_steps - s0)
    assert c.time_steps == 40 and set(ks) == {1, 2}  # the choices differ ...
    assert not np.array_equal(c.positions, d.positions)  # ... and so do the trajectories
    e = make()
    for k in ks:  # replaying d's choices without the guard gives d bit for bit
        e._advance(k, 0.01 / k)
    assert np.array_equal(e.positions, d.positions) and np.array_equal(e.polarities, d.polarities)
