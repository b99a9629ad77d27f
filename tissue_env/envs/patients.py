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

import numpy as np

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
