"""Observables of two-type tissues and the paper's predictors of selection.

Type 0 is the resident, type 1 the mutant throughout.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats


def mutant_fraction(tissue, mutant=1) -> float:
    ct = tissue.cell_types
    return float(np.mean(ct == mutant))


def logit(f):
    f = np.asarray(f, dtype=float)
    return np.log(f / (1 - f))


def selection_from_logit(times, fractions, level=0.95):
    """Selection coefficient s = d ln(f/(1-f)) / dt.

    ``fractions``: shape (replicates, len(times)).  Each replicate gets a
    least-squares slope over the times where 0 < f < 1; s is their mean,
    with a Student-t interval over replicates (half-width returned).
    Returns (s, half_width, slopes).
    """
    t = np.asarray(times, dtype=float)
    F = np.atleast_2d(np.asarray(fractions, dtype=float))
    slopes = []
    for f in F:
        ok = (f > 0) & (f < 1)
        if ok.sum() >= 3:
            slopes.append(np.polyfit(t[ok], logit(f[ok]), 1)[0])
    slopes = np.array(slopes)
    if len(slopes) == 0:
        raise ValueError("no replicate has three or more times with 0 < f < 1")
    if len(slopes) == 1:
        return float(slopes[0]), math.inf, slopes
    hw = stats.t.ppf(0.5 + level / 2, len(slopes) - 1) * slopes.std(ddof=1) / math.sqrt(len(slopes))
    return float(slopes.mean()), float(hw), slopes


def mixture_selection(areas_m, areas_r, a0_m, a0_r, lam):
    """No-growth-mixture estimate s = lam (<a_m> - a0_m - (<a_r> - a0_r)).

    ``areas_m``, ``areas_r``: per-sample mean areas (one value per
    time-averaged sample, ideally decorrelated).  Returns (s, standard error).
    """
    am = np.asarray(areas_m, dtype=float)
    ar = np.asarray(areas_r, dtype=float)
    d = am - ar
    s = lam * (d.mean() - (a0_m - a0_r))
    se = lam * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else math.inf
    return float(s), float(se)


def fit_c(areas, perimeters):
    """c = dp/da: least-squares slope of perimeter against area."""
    a = np.asarray(areas, dtype=float).ravel()
    p = np.asarray(perimeters, dtype=float).ravel()
    return float(np.polyfit(a, p, 1)[0])


def hexagon_c(a=1.0):
    """dp/da of a regular hexagon, p = sqrt(8 sqrt(3) a)."""
    return float(math.sqrt(8 * math.sqrt(3)) / (2 * math.sqrt(a)))


def mean_field_s(lam, gamma, c, d_a0=0.0, d_p0=0.0, K=1.0):
    """Mean-field selection (the mean-field theory of Brézin and Korolev, arXiv:2405.07899): s_A + s_P with
    s_A = -lam d_a0 gamma c^2 / (K + gamma c^2), s_P = lam d_p0 gamma c / (K + gamma c^2).

    The paper writes K = 1; minimising the two-type energy
    f [K/2 (a_m - a0_m)^2 + gamma/2 (p_m - p0_m)^2] + (1 - f) [...]_r with
    p = pbar + c delta_a under the area constraint gives the K above.
    Array arguments broadcast."""
    g = gamma * np.asarray(c) ** 2
    out = -lam * np.asarray(d_a0) * g / (K + g) + lam * np.asarray(d_p0) * gamma * np.asarray(c) / (K + g)
    return float(out) if np.ndim(out) == 0 else out
