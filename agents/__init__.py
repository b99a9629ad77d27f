"""Controllers on one call: ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (action, state)`` (SB3's).

Scripted: :class:`NoTherapy`, :class:`ConstantDose`, :class:`Threshold`,
:class:`MeanField`, :class:`MixturePredictor`.  RL: :func:`load_sb3` loads a
model trained by ``python -m tissue_env.training.sb3`` or
``python -m tissue_env.training.zoo`` (SB3 models already answer
``predict``).  :class:`ParallelAdapter` gives any of them the dict-in/dict-out
call of the PettingZoo env.  Offline track: :func:`behaviour_policy` (the
clinicians whose records make the datasets), :func:`load_offline` (agents
learned from them).
"""
from tissue_env.evaluation import NormalizedObservations

from .base import Agent, ParallelAdapter, action_from_doses
from .behaviour import BEHAVIOURS, Behaviour, behaviour_policy
from .belief import BeliefPlanner
from .loading import ModelFileError, load_sb3
from .mixture import MixturePredictor
from .offline import OfflineAgent, load_offline
from .planner import Planner
from .reference import AdaptiveTherapy, PhenotypeInference, ResidentLossFeedback, ToxicityAware, reference_policy
from .scripted import ConstantDose, MeanField, NoTherapy, Threshold

__all__ = ["Agent", "ParallelAdapter", "action_from_doses", "NoTherapy", "ConstantDose", "Threshold", "MeanField",
           "MixturePredictor", "AdaptiveTherapy", "ToxicityAware", "ResidentLossFeedback", "PhenotypeInference",
           "reference_policy", "load_sb3", "behaviour_policy", "Behaviour", "BEHAVIOURS",
           "load_offline", "OfflineAgent", "ModelFileError", "check_spaces", "NormalizedObservations", "SCRIPTED",
           "Planner", "BeliefPlanner"]

SCRIPTED = {"no_therapy": NoTherapy, "constant": ConstantDose, "threshold": Threshold, "mean_field": MeanField,
            "mixture": MixturePredictor}


def check_spaces(model, env, trained_on=None):
    """Raise ValueError unless ``model``'s observation and action spaces equal ``env``'s.

    :param model: anything with ``observation_space`` and ``action_space``.
    :param env: an env, or a registered id.
    :param trained_on: what the model was trained on, for the message.
    :raises ValueError: naming the space that differs.
    """
    if isinstance(env, str):
        import gymnasium as gym

        import tissue_env  # noqa: F401  (registers the ids)

        e = gym.make(env)
        env_id, obs_space, act_space = env, e.observation_space, e.action_space
        e.close()
    else:
        env_id = getattr(getattr(env, "spec", None), "id", type(env).__name__)
        obs_space, act_space = env.observation_space, env.action_space
    for what, mine, theirs in (("observation", model.observation_space, obs_space),
                               ("action", model.action_space, act_space)):
        if mine != theirs:
            raise ValueError(f"the model (trained on {trained_on or 'an unknown env'}) has {what} space {mine}; "
                             f"the env {env_id} has {theirs}: a model acts only on the spaces it was trained on")
