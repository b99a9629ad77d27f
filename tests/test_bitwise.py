"""Trajectories are bitwise those recorded from the step loop before it was compiled per scene.

tests/data/bitwise_reference.npz holds, for each scene of tests/_bitwise_scenes.py (mechanics only, growth,
growth with mutation and the Bernoulli sampler, the stiff mixture that runs the refined and adaptive rescues),
at one and two threads, the state after several step calls, recorded from commit ac5ca6e (one driver with
runtime ``par`` / ``growth_on`` flags); the growth and stiff-mixture scenes re-recorded with the tracked
Delaunay repair (issue 24.1; tests/_bitwise_scenes.py says why).  Any restructuring of the compiled loop must
leave them bit for bit.
"""
from pathlib import Path

import numba
import numpy as np
import pytest
from _bitwise_scenes import SCENES, STATS, run

REF = Path(__file__).parent / "data" / "bitwise_reference.npz"


@pytest.mark.parametrize("name,threads", SCENES, ids=[f"{n}-t{t}" for n, t in SCENES])
def test_trajectory_is_bitwise_the_recorded_one(name, threads):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip(f"needs {threads} numba threads")
    ref = np.load(REF)
    got = run(name, threads)
    stats = dict(zip(STATS, got["stats"].tolist()))
    want = dict(zip(STATS, ref[f"{name}/t{threads}/stats"].tolist()))
    assert stats == want
    for k in ("pos", "pol", "ctype"):
        np.testing.assert_array_equal(got[k], ref[f"{name}/t{threads}/{k}"], err_msg=k)
