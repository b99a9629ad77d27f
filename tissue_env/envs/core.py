"""The simulation behind both therapy environments (no Gymnasium or
PettingZoo here): build an episode, apply doses, advance, observe, reward.

Observation vector (float32), element by element:

====  =====================================================================
0     mutant fraction f
1     N / n0
2, 3  mean area of residents, mutants (0 for an absent type)
4, 5  mean perimeter of residents, mutants
6, 7  mean shape index p / sqrt(a) of residents, mutants
8, 9  mean pressure -K (a - a0) - gamma p (p - p0) / (2 a) of residents, mutants
10..  current dose of each therapy, in config order
last  elapsed fraction of the horizon, t / horizon
====  =====================================================================

Bounds (:func:`obs_bounds`): f, doses and time in [0, 1]; N / n0 in
[0, n_bounds[1] + 1]; areas, perimeters and shape indices in [0, 1e6];
pressures in [-1e6, 1e6].  A valid tissue is far inside them (a cell's area
is below the box area); the vector is clipped into them all the same.

Image: the tissue rasterised on an ``image_size`` square grid over the box
(each pixel takes the type of the nearest cell centre, i.e. of the Voronoi
cell it lies in, periodic): 0 resident, 255 mutant, uint8, shape (1, S, S)
channel-first or (S, S, 1) channel-last.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..sim.errors import SimulationError
from ..sim.growth import Growth
from ..sim.scenes import HomogeneousGrowth, Invasion
from .config import TherapyConfig

N_STATS = 10
COLOURS = np.array([[140, 190, 240], [235, 110, 85]], dtype=np.uint8)


def obs_size(cfg: TherapyConfig) -> int:
    return N_STATS + len(cfg.therapies) + 1


BIG = 1e6


def obs_bounds(cfg: TherapyConfig):
    k = len(cfg.therapies)
    lo = np.array([0, 0, 0, 0, 0, 0, 0, 0, -BIG, -BIG] + [0] * k + [0], dtype=np.float32)
    hi = np.array([1, cfg.n_bounds[1] + 1] + [BIG] * 8 + [1] * k + [1], dtype=np.float32)
    return lo, hi


def obs_names(cfg: TherapyConfig):
    return (["f", "n_over_n0", "area_r", "area_m", "perim_r", "perim_m", "q_r", "q_m", "pressure_r", "pressure_m"]
            + [f"dose_{t.name}" for t in cfg.therapies] + ["time_fraction"])


class TherapyCore:
    """One episode of a therapy on an invading mutant."""

    def __init__(self, cfg: TherapyConfig, tumour=False):
        self.cfg = cfg
        self.use_tumour = tumour
        self.tissue = None
        self.doses = np.zeros(len(cfg.therapies))
        self.tumour = {p: 0.0 for p in cfg.tumour_shifts}
        self.t = 0
        self._types_key = None
        self._summary = None
        self._bounds = obs_bounds(cfg)

    # --------------------------------------------------------------- episode
    def reset(self, seed: int):
        cfg = self.cfg
        growth = Growth(law=cfg.growth_law, sampler=cfg.sampler, max_cells=int(math.ceil(cfg.n_bounds[1] * cfg.n0)) + 16)
        scene = Invasion(n0=cfg.n0, resident=cfg.resident, mutant=cfg.mutant, f0=cfg.f0, geometry=cfg.geometry,
                         growth=growth, convention=cfg.convention)
        t = scene.build(seed=seed)
        if cfg.warmup > 0:
            t.growth = None
            t.step(int(round(cfg.warmup / cfg.dt)), cfg.dt)
            t.growth = growth
        if cfg.growth_law == "pressure":
            from ..sim.growth import homeostatic_pressure

            # P_h of the resident at n0 (a property of the scene: cached per config)
            key = (cfg.n0, cfg.resident, cfg.convention, cfg.dt)
            ph = _PH_CACHE.get(key)
            if ph is None:
                hom = HomogeneousGrowth(n0=cfg.n0, cell=cfg.resident, convention=cfg.convention)
                ph = homeostatic_pressure(hom.build(seed=0), n_steps=1000, dt=cfg.dt)
                _PH_CACHE[key] = ph
            t.growth = Growth(law="pressure", P_h=ph, sampler=cfg.sampler, max_cells=growth.max_cells)
        self._base_types = t.types  # convention already applied
        self.tissue = t
        self.doses = np.zeros(len(cfg.therapies))
        self.tumour = {p: 0.0 for p in cfg.tumour_shifts}
        self._types_key = None
        self._summary = None
        self.t = 0
        return self.info(reason="running")

    def _apply_types(self):
        key = (tuple(self.doses.tolist()), tuple(self.tumour.values()))
        if key == self._types_key:
            return
        r, m = self.cfg.cell_types(self.doses, self.tumour)
        if self.cfg.convention == "cellgpu":
            r, m = r.replace(K=2 * r.K, gamma=2 * r.gamma), m.replace(K=2 * m.K, gamma=2 * m.gamma)
        self.tissue.types = (r, m)
        self._types_key = key

    def step(self, doses, tumour=None):
        """Advance one control interval; doses already validated.
        Returns (reward, terminated, truncated, reason, error)."""
        cfg = self.cfg
        self._summary = None
        self.doses = np.asarray(doses, dtype=np.float64).copy()
        if tumour is not None:
            self.tumour = dict(tumour)
        self._apply_types()
        err = None
        reason = "running"
        try:
            # substep: a step above the stability or rate guard is split, never refused mid-episode
            self.tissue.step(cfg.steps_per_control, cfg.dt, substep=True)
        except SimulationError as e:
            if e.kind in ("too_many", "too_few"):
                reason = "collapse"
            else:
                reason, err = "error", str(e)
        self.t += 1
        n = self.tissue.n
        self._summary = self.tissue.type_summary()  # one compiled pass, reused by vector() and info()
        f = float(self._summary[1, 0] / n)
        w = cfg.reward
        reward = -w.fraction * f - w.dose * float(sum(th.cost * d for th, d in zip(cfg.therapies, self.doses)))
        if reason == "running":
            if f == 0.0:
                reason = "extinct"
            elif f >= cfg.f_max:
                reason = "fixed"
            elif not (cfg.n_bounds[0] * cfg.n0 <= n <= cfg.n_bounds[1] * cfg.n0):
                reason = "collapse"
            elif self.t >= cfg.horizon:
                reason = "horizon"
        reward += {"extinct": w.extinction, "fixed": -w.fixation, "collapse": -w.collapse}.get(reason, 0.0)
        terminated = reason in ("extinct", "fixed", "collapse")
        truncated = reason in ("horizon", "error")
        return float(reward), terminated, truncated, reason, err

    # ----------------------------------------------------------- observation
    def vector(self):
        cfg = self.cfg
        t = self.tissue
        summ = self._summary if self._summary is not None else t.type_summary()
        out = np.zeros(obs_size(cfg), dtype=np.float32)
        out[0] = summ[1, 0] / t.n
        out[1] = t.n / cfg.n0
        out[2:10] = summ[:2, 1:].T.ravel()  # (area_r, area_m, perim_r, perim_m, q_r, q_m, P_r, P_m)
        k = len(cfg.therapies)
        out[N_STATS:N_STATS + k] = self.doses
        out[-1] = min(self.t / cfg.horizon, 1.0)
        if not np.all(np.isfinite(out)):  # cannot happen for a valid tissue; never pass NaN on
            raise SimulationError(f"non-finite observation {out.tolist()} at control step {self.t}", kind="other")
        lo, hi = self._bounds
        return np.clip(out, lo, hi)

    def labels(self, size):
        """Type of the Voronoi cell under each pixel of a size x size grid (row 0 at the top)."""
        t = self.tissue
        L = t.box
        pos = t.positions
        tree = cKDTree(pos, boxsize=L * (1 + 1e-12))
        g = (np.arange(size) + 0.5) / size
        X, Y = np.meshgrid(g * L[0], g[::-1] * L[1])
        _, idx = tree.query(np.column_stack([X.ravel(), Y.ravel()]))
        return t.cell_types[idx].reshape(size, size), idx.reshape(size, size)

    def image(self):
        cfg = self.cfg
        lab, _ = self.labels(cfg.image_size)
        img = (lab == 1).astype(np.uint8) * 255
        return img[None] if cfg.channels_first else img[..., None]

    def frame(self, size=256):
        """RGB picture (H, W, 3) uint8: cells coloured by type, edges dark, a dose bar per therapy at the top."""
        lab, idx = self.labels(size)
        rgb = COLOURS[lab].copy()
        edge = np.zeros((size, size), dtype=bool)
        edge[:, :-1] |= idx[:, :-1] != idx[:, 1:]
        edge[:-1, :] |= idx[:-1, :] != idx[1:, :]
        rgb[edge] = (40, 40, 40)
        k = len(self.cfg.therapies)
        bar = np.full((8 * k + 4, size, 3), 255, dtype=np.uint8)
        for i, d in enumerate(self.doses):
            bar[2 + 8 * i: 8 + 8 * i, : int(round(d * (size - 1))) + 1] = (60, 160, 60)
        return np.concatenate([bar, rgb], axis=0)

    def info(self, reason, error=None):
        t = self.tissue
        st = t._stats  # read-only here; the public t.stats copies the rebuild log every call
        summ = self._summary if self._summary is not None else t.type_summary()
        out = {"reason": reason, "n": t.n, "f": float(summ[1, 0] / t.n), "sim_time": self.cfg.warmup + self.t * self.cfg.control_interval,
               "control_step": self.t, "flips": st["flips"], "rebuilds": st["rebuilds"], "births": st["births"],
               "deaths": st["deaths"], "doses": self.doses.copy()}
        if reason not in ("running",):
            out["end"] = reason  # only on the last step: survives merging with a reset's info (SuperSuit does that)
        if self.use_tumour:
            out["tumour"] = dict(self.tumour)
        if error is not None:
            out["error"] = error
        return out


_PH_CACHE: dict = {}
