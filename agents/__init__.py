"""Controllers on one call: ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (action, state)`` (SB3's).

Scripted: :class:`NoTherapy`, :class:`ConstantDose`, :class:`Threshold`,
:class:`MeanField`, :class:`MixturePredictor`.  RL: :func:`load_sb3` loads a
model trained by ``scripts/train_sb3.py`` (SB3 models already answer
``predict``).  :class:`ParallelAdapter` gives any of them the dict-in/dict-out
call of the PettingZoo env.
"""
from .base import Agent, ParallelAdapter, action_from_doses
from .mixture import MixturePredictor
from .reference import AdaptiveTherapy, PhenotypeInference, ResidentLossFeedback, ToxicityAware, reference_policy
from .scripted import ConstantDose, MeanField, NoTherapy, Threshold

__all__ = ["Agent", "ParallelAdapter", "action_from_doses", "NoTherapy", "ConstantDose", "Threshold", "MeanField",
           "MixturePredictor", "AdaptiveTherapy", "ToxicityAware", "ResidentLossFeedback", "PhenotypeInference",
           "reference_policy", "load_sb3", "SCRIPTED"]

SCRIPTED = {"no_therapy": NoTherapy, "constant": ConstantDose, "threshold": Threshold, "mean_field": MeanField,
            "mixture": MixturePredictor}


def load_sb3(path, algo=None, device="cpu"):
    """Load a Stable-Baselines3 model saved by scripts/train_sb3.py.  ``algo``
    (e.g. "PPO") is read from the sidecar ``<path>.json`` when not given."""
    import json
    from pathlib import Path

    import stable_baselines3 as sb3

    p = Path(path)
    if algo is None:
        meta = p.with_suffix(".json")
        if not meta.exists():
            raise ValueError(f"algo not given and {meta} missing; pass algo='PPO' (or the algorithm used)")
        algo = json.loads(meta.read_text())["algo"]
    if not hasattr(sb3, algo):
        raise ValueError(f"algo = {algo!r} is invalid; allowed: an algorithm of stable_baselines3 (PPO, SAC, ...)")
    return getattr(sb3, algo).load(p, device=device)
