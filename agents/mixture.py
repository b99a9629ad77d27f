"""The no-growth-mixture predictor: the paper's way of reading a mutant's
fate off a static tissue, turned into a controller.

For each candidate dose vector it simulates, once, a 50-50 mixture of the
dosed resident and mutant without birth or death and turns the mean areas
into ``s(dose) = lam_m (<a_m> - a0_m) - lam_r (<a_r> - a0_r)`` (the mean
of ``rb - rd = lam x`` per type).  Results are cached on disk (one JSON per
candidate, keyed by a hash of its inputs and of the simulator's and this
module's source, so a physics change never serves an old s), so a
second agent for the same scene starts at once.  The policy doses the
cheapest candidate with ``s <= -margin``; if none, the one with the least s.
Known bias (docs/report.md): the static mixture overestimates |s| by 3-4.6x
in a growing tissue; the sign is right, which is what the policy needs.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.config import TherapyConfig
from tissue_env.sim import Tissue
from tissue_env.sweep import Run, run_sweep

from .base import Agent
from .scripted import cheapest_below, dose_grid


def default_cache_dir() -> Path:
    return Path(os.environ.get("TISSUE_ENV_CACHE", Path.home() / ".cache" / "tissue_env")) / "mixture"


def mixture_s(cfg, seed):
    """One candidate: cfg holds the two cell types (dicts), n, equil, samples, reps, dt."""
    from tissue_env.sim import CellType

    c0 = time.perf_counter()
    r, m = CellType(**cfg["resident"]), CellType(**cfg["mutant"])
    vals = []
    for rep in range(cfg["reps"]):
        t = Tissue.random(cfg["n"], types=[r, m], fractions=[0.5, 0.5], seed=seed + rep)
        steps = int(round(1.0 / cfg["dt"]))
        t.step(int(round(cfg["equil"] / cfg["dt"])), cfg["dt"], substep=True)
        ct = t.cell_types
        g = []
        for _ in range(cfg["samples"]):
            t.step(steps, cfg["dt"], substep=True)
            a = t.areas()
            g.append(m.lam * (a[ct == 1].mean() - m.a0) - r.lam * (a[ct == 0].mean() - r.a0))
        vals.append(float(np.mean(g)))
    v = np.array(vals)
    se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.inf
    return {"s": float(v.mean()), "se": se, "wall_s": time.perf_counter() - c0}


def _code_stamp():
    """What a cached s(dose) depends on besides its inputs: the simulator's
    source (every module of tissue_env.sim) and this module's :func:`mixture_s`."""
    import inspect

    from tissue_env.sim._jit import sim_stamp

    own = hashlib.sha256(inspect.getsource(mixture_s).encode()).hexdigest()[:8]
    return f"{sim_stamp()}-{own}"


def _mixture_runs(pairs, dt, n, equil, samples, reps):
    runs = []
    for r, m in pairs:
        cfg = {"resident": r.as_dict(), "mutant": m.as_dict(), "n": n, "equil": float(equil),
               "samples": samples, "reps": reps, "dt": dt, "code": _code_stamp()}
        key = hashlib.sha1(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:20]
        runs.append(Run(key, cfg, seed=12345))
    return runs


def predicted_s(pairs, dt=0.01, n=100, equil=10.0, samples=20, reps=2, cache_dir=None, workers=1, progress=False,
                with_se=False):
    """The no-growth-mixture prediction of s for each (resident, mutant) pair
    of kernel cell types (cached on disk, one JSON per pair)."""
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    runs = _mixture_runs(pairs, dt, n, equil, samples, reps)
    res = run_sweep(runs, mixture_s, cache, workers=workers, progress=progress, desc="mixture predictor")
    bad = [r.key for r in runs if not res[r.key]["ok"]]
    if bad:
        raise RuntimeError(f"mixture runs failed: {res[bad[0]]['error']}")
    s = np.array([res[r.key]["result"]["s"] for r in runs])
    if not with_se:
        return s
    return s, np.array([res[r.key]["result"]["se"] for r in runs]), float(
        sum(res[r.key]["result"]["wall_s"] for r in runs))


class MixturePredictor(Agent):
    """See the module note.  ``levels`` candidate doses per therapy; each
    candidate: ``reps`` tissues of ``n`` cells, ``equil`` time units of
    relaxation, ``samples`` one time unit apart.

    :param config: the env's TherapyConfig.
    :param margin: the s the chosen doses must reach below 0 (>= 0).
    :param levels: candidate doses per therapy (>= 2).
    :param n: cells of each candidate's mixture (>= 16).
    :param equil: time units of relaxation before the samples.
    :param samples: samples of the mean areas, one time unit apart (>= 1).
    :param reps: tissues per candidate (>= 1).
    :param cache_dir: where the predictions are cached (None: :func:`default_cache_dir`).
    :param workers: processes that simulate the candidates not cached.
    :param progress: show a progress bar while simulating.
    :raises ValueError: for an integer option out of range or a bad margin.
    """

    name = "mixture"

    def __init__(self, config: TherapyConfig, margin=0.1, levels=5, n=100, equil=10.0, samples=20, reps=2,
                 cache_dir=None, workers=1, progress=False):
        super().__init__(config)
        for nm, v, lo in (("n", n, 16), ("samples", samples, 1), ("reps", reps, 1), ("levels", levels, 2)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise invalid(f"{nm}", v, f"an integer >= {lo}")
        if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
            raise invalid("margin", margin, "a finite number >= 0")
        self.margin = float(margin)
        self.grid = dose_grid(self.k, levels)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        pairs = [config.cell_types(d, kernel=True)[:2] for d in self.grid]
        c0 = time.perf_counter()
        self.s_pred, self.s_se, self.sim_seconds = predicted_s(pairs, config.dt, n, equil, samples, reps,
                                                               self.cache_dir, workers, progress, with_se=True)
        self.build_seconds = time.perf_counter() - c0
        self._choice, self._index = cheapest_below(config, self.grid, self.s_pred, self.margin)

    @property
    def table(self):
        """[(doses, predicted s, its standard error)] for every candidate."""
        return [(tuple(d.tolist()), float(s), float(e)) for d, s, e in zip(self.grid, self.s_pred, self.s_se)]

    def doses(self, obs):
        """The chosen candidate (the same every step).

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        return self._choice.copy()
