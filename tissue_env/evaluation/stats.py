"""What the benchmark reports of a set of episode records: mean returns with their t and bootstrap intervals,
paired differences on common seeds, outcome counts with Wilson intervals, normalised scores."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Interval:
    """A mean and an interval around it (``str``: ``"mean [lo, hi]"``, two decimals).

    :param mean: the mean.
    :param lo: the interval's lower end.
    :param hi: its upper end.
    :param n: the number of values behind it.
    """

    mean: float
    lo: float
    hi: float
    n: int

    def __str__(self):
        return f"{self.mean:.2f} [{self.lo:.2f}, {self.hi:.2f}]"


def seed_mean(values, axis=0) -> np.ndarray:
    """The mean over training seeds, exact where the seeds agree: where every seed has the same value (e.g. a
    residual agent whose seeds all kept its base policy), that value itself, not the mean's rounding of it, so
    a policy equal to another bit for bit stays equal (a paired difference of exactly 0, not told apart).

    :param values: an array-like with the seeds along ``axis``.
    :param axis: the seeds' axis.
    :returns: the mean along ``axis`` (a float array; a 0-d array for 1-d input).
    """
    x = np.asarray(values, dtype=float)
    first = np.take(x, [0], axis=axis)
    same = np.all(x == first, axis=axis)
    return np.where(same, np.squeeze(first, axis=axis), np.mean(x, axis=axis))


def t_interval(x, level=0.95) -> Interval:
    """Mean and its t interval.

    :param x: the values.
    :param level: the confidence level.
    :returns: the :class:`Interval` (infinite ends for fewer than 2 values).
    """
    from scipy import stats

    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    m = float(x.mean())
    if n < 2:
        return Interval(m, -math.inf, math.inf, n)
    h = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return Interval(m, m - h, m + h, n)


def returns(records):
    """The episodes' returns.

    :param records: episode records (:func:`~tissue_env.evaluation.run_episode`).
    :returns: a float array, in the records' order.
    """
    return np.array([r["return"] for r in records])


def paired(a_records, b_records, level=0.95) -> Interval:
    """Mean of a - b over common seeds, with its t interval.

    :param a_records: one policy's episode records.
    :param b_records: another's, on (some of) the same seeds.
    :param level: the confidence level.
    :returns: the :class:`Interval` of the paired difference of returns.
    :raises ValueError: when the two share no seed.
    """
    a = {r["seed"]: r["return"] for r in a_records}
    b = {r["seed"]: r["return"] for r in b_records}
    common = sorted(set(a) & set(b))
    if not common:
        raise ValueError("paired: the two sets of records share no seed")
    return t_interval([a[s] - b[s] for s in common], level)


def outcomes(records):
    """How the episodes ended.

    :param records: episode records.
    :returns: ``{outcome: count}``.
    """
    out = {}
    for r in records:
        out[r["outcome"]] = out.get(r["outcome"], 0) + 1
    return out


def wilson(k, n, level=0.95):
    """Wilson score interval of a proportion k / n.

    :param k: the successes.
    :param n: the trials (0: the interval (0, 1)).
    :param level: the confidence level.
    :returns: ``(lo, hi)``.
    """
    from scipy import stats

    if n == 0:
        return (0.0, 1.0)
    z = float(stats.norm.ppf(0.5 + level / 2))
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, c - h), min(1.0, c + h))


def bootstrap_interval(x, level=0.95, n_boot=4000, seed=0) -> Interval:
    """Mean and its percentile-bootstrap interval (resampling the episodes).

    :param x: the values.
    :param level: the confidence level.
    :param n_boot: the bootstrap resamples.
    :param seed: the resampling's seed.
    :returns: the :class:`Interval`.
    """
    x = np.asarray(x, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (n_boot, len(x)))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(float(x.mean()), float(lo), float(hi), len(x))


def normalized(mean, zero, one):
    """Score on the scale 0 = ``zero`` (no therapy), 1 = ``one`` (oracle or best reference).

    :param mean: the mean return to score.
    :param zero: the mean return that scores 0.
    :param one: the mean return that scores 1.
    :returns: the score (NaN when ``zero == one``).
    """
    return (mean - zero) / (one - zero) if one != zero else math.nan


def summary(records, baseline=None, zero=None, one=None, level=0.95):
    """What the leaderboard reports for one agent on one task: mean return
    with its t and bootstrap intervals, outcome counts with Wilson intervals,
    mean time to outcome (control steps), dose and peak toxicity, and, with
    ``baseline``, the paired difference on the common seeds; with ``zero``
    and ``one`` the normalised score.

    :param records: the agent's episode records.
    :param baseline: another agent's records (for the paired difference), or None.
    :param zero: the mean return of no therapy (with ``one``: the normalised score), or None.
    :param one: the mean return of the oracle or best reference, or None.
    :param level: the confidence level of every interval.
    :returns: ``{"n", "mean", "bootstrap", "steps", "dose", "toxicity_max", "outcomes"[, "paired"][,
        "score"]}``; ``outcomes``: ``{outcome: (count, (lo, hi))}``.
    """
    ret = returns(records)
    n = len(records)
    out = {"n": n, "mean": t_interval(ret, level), "bootstrap": bootstrap_interval(ret, level),
           "steps": float(np.mean([r["steps"] for r in records])),
           "dose": float(np.mean([r["dose"] for r in records])),
           "toxicity_max": float(np.mean([r.get("toxicity_max", 0.0) for r in records])),
           "outcomes": {k: (v, wilson(v, n, level)) for k, v in sorted(outcomes(records).items())}}
    if baseline is not None:
        out["paired"] = paired(records, baseline, level)
    if zero is not None and one is not None:
        out["score"] = normalized(float(ret.mean()), zero, one)
    return out
