"""Scripted controllers: no therapy, constant dose, threshold (bang-bang),
and the mean-field predictor."""
from __future__ import annotations

import itertools
import math

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.config import TherapyConfig
from tissue_env.sim import observables as obs_mod

from .base import Agent


class NoTherapy(Agent):
    """No dose, ever (the benchmark's zero).

    :param config: the env's TherapyConfig.
    """

    name = "no_therapy"

    def doses(self, obs):
        """Zero for every therapy.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        return np.zeros(self.k)


class ConstantDose(Agent):
    """The same doses every step (default: full dose of every therapy).

    :param config: the env's TherapyConfig.
    :param doses: one dose per therapy in [0, 1], or None (1 for each).
    :raises ValueError: for doses of another length or out of [0, 1].
    """

    name = "constant"

    def __init__(self, config: TherapyConfig, doses=None):
        super().__init__(config)
        d = np.ones(self.k) if doses is None else np.asarray(doses, dtype=np.float64)
        if d.shape != (self.k,) or not np.all(np.isfinite(d)) or d.min() < 0 or d.max() > 1:
            raise invalid("doses", doses, f"{self.k} numbers in [0, 1]")
        self._d = d

    def doses(self, obs):
        """The constant doses.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        return self._d.copy()


class Threshold(Agent):
    """Bang-bang on the mutant fraction with hysteresis: full dose of the
    chosen therapies once f > f_on, off again once f < f_off.

    :param config: the env's TherapyConfig.
    :param f_on: the tumour fraction (or, with biopsies, the marker) above which it doses.
    :param f_off: the one below which it stops (``0 <= f_off <= f_on <= 1``).
    :param therapies: the indices of the therapies it gives.
    :raises ValueError: for thresholds out of order or unknown therapies.
    """

    name = "threshold"

    def __init__(self, config: TherapyConfig, f_on=0.15, f_off=0.05, therapies=(0,)):
        super().__init__(config)
        if not (0 <= f_off <= f_on <= 1):
            raise ValueError(f"f_on = {f_on!r}, f_off = {f_off!r} are invalid; allowed: 0 <= f_off <= f_on <= 1")
        bad = [j for j in therapies if not (isinstance(j, int) and 0 <= j < self.k)]
        if bad or not therapies:
            raise invalid("therapies", therapies, f"indices in 0..{self.k - 1}")
        self.f_on, self.f_off, self.which = f_on, f_off, list(therapies)

    def doses(self, obs):
        """Full dose of the chosen therapies while on (with hysteresis).

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        on = bool(self._state) if self._state is not None else False
        f = obs[self.ix["f"]] if "f" in self.ix else obs[self.ix["marker"]]
        on = f > self.f_on or (on and f >= self.f_off)
        self._state = on
        d = np.zeros(self.k)
        if on:
            d[self.which] = 1.0
        return d


def dose_grid(k, levels=None):
    """Candidate dose vectors: levels per therapy (default 11 for k <= 2, 5 for k <= 4, else 3).

    :param k: the number of therapies.
    :param levels: dose levels per therapy, or None.
    :returns: an array (levels ** k, k).
    """
    if levels is None:
        levels = 11 if k <= 2 else (5 if k <= 4 else 3)
    g = np.linspace(0.0, 1.0, levels)
    return np.array(list(itertools.product(g, repeat=k)))


def cheapest_below(cfg, grid, s_pred, margin):
    """The dose vector of least cost whose predicted s <= -margin; if none,
    the one of least s (ties: least cost).

    :param cfg: the TherapyConfig (the therapies' costs).
    :param grid: the candidate dose vectors.
    :param s_pred: the predicted s of each.
    :param margin: how far below 0 s must be.
    :returns: ``(doses, index in grid)``.
    """
    cost = grid @ np.array([t.cost for t in cfg.therapies])
    ok = s_pred <= -margin
    if ok.any():
        i = np.flatnonzero(ok)[np.argmin(cost[ok])]
    else:
        i = np.lexsort((cost, s_pred))[0]
    return grid[i].copy(), int(i)


class MeanField(Agent):
    """Doses so that the mean-field selection coefficient is below
    ``-margin`` at least cost (the paper's mean-field prediction, tissue_env.sim.observables.mean_field_s):
    ``s = -lam d_a0 gamma c^2 / (K + gamma c^2) + lam d_p0 gamma c / (K + gamma c^2)``
    with d_a0, d_p0 the mutant-minus-resident preferred area and perimeter
    under the candidate doses (side effects on residents included), lam of
    the mutant, K and gamma of the resident.  ``c = dp/da`` is estimated from
    what the agent observes: at a fixed shape ``p = q sqrt(a)``, so
    ``c = q / (2 sqrt(a))`` from the observed mean shape index and area,
    averaged over the two types (the hexagon value, 1.861, if a type is
    absent).  ``c="hexagon"`` fixes it to the hexagon value.

    :param config: the env's TherapyConfig (an exact observation, not ``"biopsy"``).
    :param margin: the s the doses must reach below 0 (>= 0).
    :param c: ``"observed"`` or ``"hexagon"``.
    :param levels: dose levels per therapy of the candidates (None: :func:`dose_grid`'s default).
    :raises ValueError: for an unknown ``c``, a bad margin, or a biopsy observation.
    """

    name = "mean_field"

    def __init__(self, config: TherapyConfig, margin=0.1, c="observed", levels=None):
        super().__init__(config)
        if c not in ("observed", "hexagon"):
            raise invalid("c", c, "'observed', 'hexagon'")
        if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
            raise invalid("margin", margin, "a finite number >= 0")
        self.margin, self.c_mode = float(margin), c
        self.grid = dose_grid(self.k, levels)
        if config.observation == "biopsy":
            raise ValueError("MeanField reads exact per-type means; allowed: observation 'vector' or 'dict'")
        d_a0, d_p0, lam, K, gamma = [], [], [], [], []
        for d in self.grid:
            r, m = config.cell_types(d, kernel=True)[:2]
            d_a0.append(m.a0 - r.a0)
            d_p0.append(m.p0 - r.p0)
            lam.append(m.lam)
            K.append(r.K)
            gamma.append(r.gamma)
        self._d_a0, self._d_p0 = np.array(d_a0), np.array(d_p0)
        self._lam, self._K, self._gamma = np.array(lam), np.array(K), np.array(gamma)
        self.last_c = obs_mod.hexagon_c()

    def c_from(self, obs):
        """``c = dp/da`` from an observation (the hexagon value where a type is absent or ``c="hexagon"``).

        :param obs: one observation vector.
        :returns: c.
        """
        ix = self.ix
        if self.c_mode == "hexagon" or obs[ix["f"]] <= 0 or obs[ix["f"]] >= 1:
            return obs_mod.hexagon_c()
        cs = [obs[ix[f"q_{t}"]] / (2 * math.sqrt(obs[ix[f"area_{t}"]])) for t in ("r", "m")
              if obs[ix[f"area_{t}"]] > 0]   # a type absent (e.g. the sensitive mutant gone, the resistant left)
        return float(np.mean(cs)) if cs else obs_mod.hexagon_c()

    def s_table(self, c):
        """Predicted s for every candidate dose vector in ``self.grid``.

        :param c: ``dp/da`` of the tissue.
        :returns: one s per candidate.
        """
        return obs_mod.mean_field_s(self._lam, self._gamma, c, self._d_a0, self._d_p0, K=self._K)

    def doses(self, obs):
        """The cheapest candidate whose predicted s is below ``-margin``.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        self.last_c = self.c_from(obs)
        d, _ = cheapest_below(self.config, self.grid, self.s_table(self.last_c), self.margin)
        return d
