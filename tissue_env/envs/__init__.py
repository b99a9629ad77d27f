"""Therapy environments: :class:`TherapyEnv` (Gymnasium) and
:class:`TherapyParallelEnv` (PettingZoo), on one simulation core."""
from .config import PRESETS, RewardWeights, Shift, Therapy, TherapyConfig, default_therapies, preset

__all__ = ["TherapyEnv", "TherapyParallelEnv", "TherapyConfig", "Therapy", "Shift", "RewardWeights",
           "default_therapies", "ENV_IDS", "PRESETS", "preset"]

# Gymnasium id -> preset name (registered in tissue_env/__init__.py)
ENV_IDS = {
    "tissue_env/Therapy-v0": "default",
    "tissue_env/TherapySymmetric-v0": "symmetric",
    "tissue_env/TherapyDiscrete-v0": "discrete",
    "tissue_env/TherapyImage-v0": "image",
    "tissue_env/TherapyLiquid-v0": "liquid",
    "tissue_env/TherapyEasy-v0": "easy",
}


def __getattr__(name):  # import the Gymnasium/PettingZoo classes on first use
    if name == "TherapyEnv":
        from .therapy_env import TherapyEnv

        return TherapyEnv
    if name == "TherapyParallelEnv":
        from .parallel_env import TherapyParallelEnv

        return TherapyParallelEnv
    raise AttributeError(name)
