"""Slow physics checks (marked; CI runs them)."""
import csv
from pathlib import Path

import numpy as np
import pytest

from tissue_env.sim import CellType, Tissue

# shape index and energy per cell from the cellGPU reference code at matched units, kept with the tests
REF = Path(__file__).resolve().parent / "data" / "cellgpu_spv_n1024.csv"


def mean_q_e(t, n_avg, every=100, dt=0.01):
    q, e = [], []
    for _ in range(n_avg // every):
        t.step(every, dt)
        q.append(t.shape_index())
        e.append(t.energy() / t.n)
    return float(np.mean(q)), float(np.mean(e))


@pytest.mark.slow
def test_shape_index_solid_plateau_and_fluid_rise():
    q = {}
    for p0 in (3.5, 3.7, 3.9, 4.1):
        t = Tissue.random(400, types=[CellType(p0=p0, v0=0.05, Dr=1.0)], seed=1)
        t.step(10_000, 0.01)
        q[p0] = mean_q_e(t, 10_000)[0]
    # solid-like: q pinned near 3.81, no longer following p0
    assert 3.78 <= q[3.5] <= 3.86 and 3.78 <= q[3.7] <= 3.86
    assert abs(q[3.7] - q[3.5]) < 0.03
    # fluid-like: q follows p0
    assert abs(q[3.9] - 3.9) < 0.02 and abs(q[4.1] - 4.1) < 0.02
    assert q[4.1] - q[3.9] > 0.15


def reference_rows():
    if not REF.exists():
        raise FileNotFoundError(f"reference table {REF} is missing")
    lines = [ln for ln in open(REF) if not ln.startswith("#")]
    return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(lines)]


@pytest.mark.slow
@pytest.mark.parametrize("K", [1.0, 2.0])
def test_matches_cellgpu_reference_in_fluid(K):
    """cellGPU, N = 1024, p0 = 3.9: independent starts agree to ~1e-4 in q.  Energy per cell: the 0.5 % of
    docs/simulator.md is python -m studies.paper.compare_cellgpu's average over 3e5 steps (results/
    cellgpu_comparison.md: 0.0 % at p0 = 3.9); this test averages 2e4 steps after 2e4, over which 8 starts
    (seeds 0-3, K = 1 and 2) scattered from -1.0 % to +2.4 % around the reference (seed 0: +0.5 %, +1.5 %),
    hence 3 %."""
    row = next(r for r in reference_rows() if r["K"] == K and r["p0"] == 3.9)
    t = Tissue.random(1024, types=[CellType(K=K, gamma=row["gamma"], p0=3.9, v0=0.05, Dr=1.0)], seed=0)
    t.step(20_000, 0.01)
    q, e = mean_q_e(t, 20_000)
    assert abs(q - row["q"]) < 1.5e-3
    assert e == pytest.approx(row["E_per_cell"], rel=0.03)
