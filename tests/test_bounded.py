"""Bounded work: the substep budget, Ctrl-C within a second, no silent truncation of large rings."""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tissue_env.sim import CellType, Growth, SimulationError, Tissue, WorkBudgetError, driver
from tissue_env.sim import tissue as tissue_mod


def test_substep_budget_refuses_up_front_with_the_count():
    # the reproducer: 1.5 M substeps (19 s) for one step before
    t = Tissue.random(100, types=[CellType(a0=1e5, K=1000.0)], seed=0)
    before = t.positions
    t0 = time.perf_counter()
    with pytest.raises(WorkBudgetError, match=r"max_substeps = 1000 per step") as e:
        t.step(1, 0.01, substep=True)
    assert time.perf_counter() - t0 < 5
    k = int(e.value.args[0].split("needs k = ")[1].split()[0])
    assert k > 1000 and f"max_substeps={k}" in str(e.value)
    assert np.array_equal(t.positions, before) and t.time_steps == 0


def test_substep_budget_is_exactly_the_documented_limit():
    t = Tissue.random(64, types=[CellType(K=20.0, gamma=5.0)], seed=0)
    k = math.ceil(0.05 / t.max_stable_dt())
    assert k >= 2
    with pytest.raises(ValueError, match=f"needs k = {k} substeps"):
        t.copy().step(2, 0.05, substep=True, max_substeps=k - 1)
    t.step(2, 0.05, substep=True, max_substeps=k)
    assert t.time_steps == 2 * k
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="max_substeps"):
            t.step(1, 0.01, max_substeps=bad)


def test_stiffening_within_a_call_past_the_budget_raises_and_restores(monkeypatch):
    t = Tissue.random(64, seed=0)
    before = t.positions
    lam0 = t.stiffness()[0]
    calls = []

    def stiffness():  # the geometry "stiffens" after the first guard evaluation
        calls.append(1)
        return (lam0 if len(calls) == 1 else lam0 * 1e6), 0

    monkeypatch.setattr(t, "stiffness", stiffness)
    with pytest.raises(SimulationError, match="max_substeps") as e:
        t.step(tissue_mod.GUARD_EVERY + 10, 0.01, substep=True)
    assert e.value.kind == "budget" and e.value.step == tissue_mod.GUARD_EVERY
    assert np.array_equal(t.positions, before) and t.time_steps == 0


def test_chunked_compiled_loop_is_bitwise_neutral(monkeypatch):
    """The step loop returns to Python every CHUNK_CELL_STEPS cell-steps; a trajectory must not depend on it."""
    real = driver.run_steps

    def run(chunk):
        calls = []

        def counted(*a):
            calls.append(a[0])
            return real(*a)

        monkeypatch.setattr(driver, "CHUNK_CELL_STEPS", chunk)
        monkeypatch.setattr(driver, "run_steps", counted)
        t = Tissue.random(60, types=[CellType(p0=3.9, r0=0.05)], seed=3)
        t.growth = Growth(sampler="exact")
        t.step(600)
        return t, calls
    (a, ca), (b, cb) = run(10 ** 9), run(60 * 7 + 5)  # a few long calls vs a call every 7 steps
    assert max(cb) == 7 and len(cb) >= 600 // 7 > 4 * len(ca)
    assert a.n == b.n and a.time_steps == b.time_steps == 600
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.polarities, b.polarities)
    assert np.array_equal(a.cell_types, b.cell_types)


CHILD = r"""
import signal
signal.signal(signal.SIGINT, signal.default_int_handler)  # a shell's background job starts with SIGINT ignored
import sys, time, warnings, numpy as np
from tissue_env.sim import CellType, Tissue
warnings.simplefilter("ignore")
t = Tissue.random(%s, seed=0)
t.step(5)
before = t.positions.copy()
print("ready", flush=True)
try:
    t.step(10 ** 7)  # ~15 min of work in one call
except KeyboardInterrupt:
    print("interrupted", t.time_steps == 5 and np.array_equal(t.positions, before), flush=True)
    sys.exit(0)
print("finished", flush=True)
"""


@pytest.mark.parametrize("setup", ["400", "100, types=[CellType(v0=5.0)]"], ids=["plain", "rescued steps"])
def test_sigint_interrupts_a_long_step_within_a_second(setup):
    """Plain steps (a chunk of CHUNK_CELL_STEPS), and slow steps that need the adaptive rescue (chunks shrink)."""
    p = subprocess.Popen([sys.executable, "-c", CHILD % setup], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
        time.sleep(1.5)  # well inside the compiled loop
        t0 = time.perf_counter()
        os.kill(p.pid, signal.SIGINT)
        line = p.stdout.readline().strip()
        latency = time.perf_counter() - t0
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert line == "interrupted True", (line, p.stderr.read())
    # measured 0.02 s (plain) and 0.3-0.4 s (rescued steps: one can cost ~0.05-1 s) on a 2-core VM
    assert latency < (1.0 if setup == "400" else 1.5), f"KeyboardInterrupt surfaced {latency:.2f} s after SIGINT"


def test_neighbors_and_polygons_of_a_cell_with_more_than_63_neighbours():
    L = 40.0
    m = 80
    ang = 2 * np.pi * np.arange(m) / m
    ring = np.stack([20 + 6 * np.cos(ang), 20 + 6 * np.sin(ang)], 1)
    g = np.arange(1.0, L, 2.0)
    gx, gy = np.meshgrid(g, g)
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    grid = grid[np.hypot(grid[:, 0] - 20, grid[:, 1] - 20) > 8.5]
    xy = np.concatenate([[[20.0, 20.0]], ring, grid])
    t = Tissue.from_positions(xy, L)
    nb = t.neighbors()
    assert sorted(nb[0].tolist()) == list(range(1, m + 1))  # all 80, none dropped
    poly = t.polygons()[0]
    assert poly.shape == (m, 2)
    x, y = poly[:, 0], poly[:, 1]
    assert 0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) == pytest.approx(t.areas()[0], rel=1e-9)
    # removing it is a local update that falls back to a rebuild, never a truncated ring
    t.remove_cell(0)
    assert t.n == len(xy) - 1 and abs(t.areas().sum() - L * L) < 1e-8
