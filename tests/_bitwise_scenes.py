"""Scenes whose trajectories tests/test_bitwise.py compares, bit for bit, with tests/data/bitwise_reference.npz.

The reference was recorded from the code before the step loop was split into per-scene specializations
(commit ac5ca6e): ``python tests/_bitwise_scenes.py tests/data/bitwise_reference.npz``.  Re-record only for a
change that is meant to alter trajectories, and say so in its commit message.

Re-recorded once since, with the tracked Delaunay repair (issue 24.1): a step whose Euler move inverts a
triangle is now that same Euler move, its repair tracked along it, where before it was redone as 2, 4, ...,
1024 substeps with fresh forces (and then as adaptive substeps).  The mechanics-only scene has no such step and
is bit for bit what ac5ca6e recorded (positions, polarities, types and counters); the growth scenes (83-117
refined steps in 300) and the stiff mixture (every step refined or adaptive) follow new trajectories from their
first such step.  ``tracked_steps`` joined the counters compared.
"""
import sys
import warnings

import numpy as np

from tissue_env.sim import CellType, Growth, Tissue

RES = CellType(a0=1.0, p0=3.8, K=1.0, gamma=1.0, v0=0.05, Dr=1.0)
MUT = CellType(a0=0.9, p0=3.5, K=2.5, gamma=0.4, v0=0.1, Dr=0.5)


def _mech():
    return Tissue.random(n=300, types=[RES, MUT], fractions=[0.6, 0.4], seed=3), 300, {}


def _growth():
    t = Tissue.random(150, types=[CellType(r0=2.0, lam=5.0)], seed=1)
    t.growth = Growth()
    return t, 300, {}


def _growth_mutation():
    t = Tissue.random(150, types=[CellType(r0=1.0, lam=3.0, p0=3.6), CellType(r0=1.5, lam=3.0, a0=0.8)],
                      fractions=[0.8, 0.2], seed=2)
    t.growth = Growth(sampler="bernoulli", mutation=((0, 1, 0.05),))
    return t, 300, {}


def _adaptive():
    """Stiff mixture: the refined and adaptive rescue paths run (tests/test_adaptive.py's "mixture")."""
    t = Tissue.random(100, types=[CellType(a0=0.2), CellType(a0=5.0)], fractions=[0.5, 0.5], seed=0)
    return t, 100, {"substep": True}


BUILDS = {"mech": _mech, "growth": _growth, "growth_mutation": _growth_mutation, "adaptive": _adaptive}
SCENES = [(name, th) for name in BUILDS for th in (1, 2)]
STATS = ("steps", "flips", "rebuilds", "refined_steps", "births", "deaths", "mutations", "adaptive_steps",
         "adaptive_substeps", "tracked_steps")


def run(name, threads):
    t, steps, kw = BUILDS[name]()
    t.threads = threads
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # GuardWarning / RateWarning: the adaptive scene is stiff on purpose
        for _ in range(steps // 50):  # several calls: a chunked run is bitwise the same as one call
            t.step(50, 0.01, **kw)
    st = t.stats
    return {"pos": t.positions.copy(), "pol": t.polarities.copy(), "ctype": t.cell_types.copy(),
            "stats": np.array([st.get(k, 0) for k in STATS], dtype=np.int64)}


def record(path):
    out = {}
    for name, th in SCENES:
        for k, v in run(name, th).items():
            out[f"{name}/t{th}/{k}"] = v
    np.savez_compressed(path, **out)


if __name__ == "__main__":
    record(sys.argv[1])
