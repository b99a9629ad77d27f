"""The offline-RL track: datasets of clinicians' policies in Minari's format
(:mod:`.data`), offline learners (:mod:`.learners`: behaviour cloning, CQL,
IQL, TD3+BC) and off-policy evaluation (:mod:`.ope`: FQE, per-decision and
weighted importance sampling, doubly robust) whose estimates the simulator
can check against the truth.

Doses are prescribed on a grid (:class:`.grid.DoseGrid`: 11 levels of one
therapy, 6 per therapy for two or three), as a clinic prescribes tablets:
the behaviour policies' action probabilities are then exact, and importance
sampling is defined for the deterministic policies that offline learners
return.  TD3+BC learns continuous doses; its grid-rounded version is what
OPE scores.
"""
from .grid import DoseGrid, OnGrid

__all__ = ["DoseGrid", "OnGrid"]
