"""The patient splits: which env seeds are whose.

A seed fixes the patient (the drawn phenotype and parameters) and the
initial tissue.  The benchmark (:mod:`tissue_env.evaluation`) keeps three
disjoint sets: ``TRAIN_SEEDS`` to train on (and to score a grid of constant
doses), ``VALID_SEEDS`` for everything a training run chooses (learning
curves, checkpoint choice, early stopping, hyper-parameters, which agent
family gets the long budget), ``TEST_SEEDS`` for reporting only.

``TEST2_SEEDS`` is a second test set, drawn on 2026-12-24 after the first
had been seen (the long toxicity runs' checkpoint rule was changed after
their scores on ``TEST_SEEDS``: docs/benchmark.md, "Protocol changelog").
It is frozen: never used to choose anything (no curve, checkpoint, family,
hyper-parameter, task design or fidelity level), evaluated only by
``python -m studies.benchmark.fresh_test``, and not a split an env can draw
training patients from (it is not in :data:`SPLITS`).  Its range,
200000-200199, lies outside every other set and every seed a study resets
with.
``TherapyConfig(patients="train")`` (an env option: ``gym.make(id,
patients="train")``, RL Zoo's ``env_kwargs``) makes every episode's patient
a draw from one split.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .config import TherapyConfig

TRAIN_SEEDS = tuple(range(1000, 1200))      # for training, and for scoring a grid of constant doses
VALID_SEEDS = tuple(range(50_000, 50_100))   # for choosing: curves, checkpoints, stopping, hyper-parameters
TEST_SEEDS = tuple(range(100_000, 100_200))  # for reporting only
TEST2_SEEDS = tuple(range(200_000, 200_200))  # a second, fresh test set (2026-12-24): reporting only, frozen
SPLITS = {"train": TRAIN_SEEDS, "valid": VALID_SEEDS, "test": TEST_SEEDS}


class PatientDraw:
    """The patient stream of an env with ``patients=<split>``: ``reset(seed=s)``
    restarts it from ``s`` (so a vector env seeded 0, 1, ... gives each env its
    own stream, and a run is reproducible), ``reset()`` takes the next draw
    (uniform over the split, with replacement; before any seeded reset, from
    fresh entropy, as Gymnasium seeds an env reset without a seed)."""

    def __init__(self, split: str):
        self.split = split
        self.seeds = np.asarray(SPLITS[split], dtype=np.int64)
        self.rng = None

    def next(self, seed=None) -> int:
        if seed is not None or self.rng is None:
            self.rng = np.random.default_rng(None if seed is None else [int(seed), 7])
        return int(self.rng.choice(self.seeds))


class Patient:
    """One episode's draws (see :class:`~tissue_env.envs.config.Variation`)."""

    def __init__(self, cfg: TherapyConfig, rng):
        var = cfg.variation
        self.variant, self.shifts, self.factors, self.tox_gain = None, {}, {}, 1.0
        if var is None:
            return
        if var.variants:
            w = np.array([v.weight for v in var.variants])
            v = var.variants[int(rng.choice(len(w), p=w / w.sum()))]
            self.variant = v.name
            self.shifts = {p: float(rng.uniform(lo, hi)) for p, (lo, hi) in v.shifts.items()}
        if var.spread:
            self.factors = {p: 1.0 + float(rng.uniform(-var.spread, var.spread)) for p in var.params}
        lo, hi = var.toxicity_gain
        self.tox_gain = float(rng.uniform(lo, hi)) if hi > lo else lo

    def as_dict(self):
        return {"variant": self.variant, "shifts": dict(self.shifts), "factors": dict(self.factors),
                "tox_gain": self.tox_gain}
