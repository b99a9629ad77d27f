"""Therapy environments: :class:`TherapyEnv` (Gymnasium) and
:class:`TherapyParallelEnv` (PettingZoo), on one simulation core.

``TASKS`` lists every registered id with one line on what it asks of an
agent; the ids marked "sanity" are tasks where a constant dose is optimal
(for smoke tests and debugging), the others are built so that timing,
selection or inference decide (their cards: :mod:`tissue_env.envs.tasks`).
"""
from .config import (
    PK,
    Biopsy,
    RewardWeights,
    Shift,
    Therapy,
    TherapyConfig,
    Toxicity,
    Variant,
    Variation,
    default_therapies,
)
from .presets import preset, preset_names
from .snapshot import copy_env
from .tasks import TASK_CARDS

__all__ = ["TherapyEnv", "TherapyParallelEnv", "TherapyConfig", "Therapy", "Shift", "RewardWeights", "PK",
           "Toxicity", "Biopsy", "Variant", "Variation", "default_therapies", "ENV_IDS", "env_id", "PRESETS", "TASKS",
           "preset", "copy_env"]

PRESETS = preset_names()

# Gymnasium id -> preset name (registered in tissue_env/__init__.py)
ENV_IDS = {
    "tissue_env/Therapy-v0": "default",
    "tissue_env/TherapySymmetric-v0": "symmetric",
    "tissue_env/TherapyDiscrete-v0": "discrete",
    "tissue_env/TherapyImage-v0": "image",
    "tissue_env/TherapyLiquid-v0": "liquid",
    "tissue_env/TherapyEasy-v0": "easy",
    **{f"tissue_env/{card.id}": name for name, card in TASK_CARDS.items()},
}

_SANITY = {
    "default": "sanity: 100 cells, an a0 mutant, two selective therapies; full dose of both is optimal",
    "symmetric": "sanity: the default task with actions in [-1, 1]",
    "discrete": "sanity: the default task with 3 dose levels per therapy (9 actions)",
    "image": "sanity: the default task with an image of the tissue beside the vector",
    "liquid": "sanity: the default task in a liquid-like resident tissue (p0 = 4.0)",
    "easy": "sanity: 40 cells, one helpful and one harmful therapy (smoke tests, tutorials)",
}

def env_id(preset_name: str) -> str:
    """The registered id of a preset (``env_id("toxicity") == "tissue_env/TherapyToxicity-v0"``).

    :param preset_name: the preset's name.
    :returns: its registered id.
    :raises ValueError: for a preset without one.
    """
    for k, v in ENV_IDS.items():
        if v == preset_name:
            return k
    raise ValueError(f"preset {preset_name!r} has no registered id; allowed: {sorted(ENV_IDS.values())}")


# id -> one line (sanity tasks marked as such)
TASKS = {env_id: (_SANITY[name] if name in _SANITY else TASK_CARDS[name].line) for env_id, name in ENV_IDS.items()}


def __getattr__(name):  # import the Gymnasium/PettingZoo classes on first use
    if name == "TherapyEnv":
        from .therapy_env import TherapyEnv

        return TherapyEnv
    if name == "TherapyParallelEnv":
        from .parallel_env import TherapyParallelEnv

        return TherapyParallelEnv
    raise AttributeError(name)
