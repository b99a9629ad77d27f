"""Therapy environments: :class:`TherapyEnv` (Gymnasium) and
:class:`TherapyParallelEnv` (PettingZoo), on one simulation core.

``TASKS`` lists every registered id with one line on what it asks of an
agent; the ids marked "sanity" are tasks where a constant dose is optimal
(for smoke tests and debugging), the others are built so that timing,
selection or inference decide (their cards: :mod:`tissue_env.envs.tasks`).
"""
from tissue_env._checks import invalid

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
           "preset", "copy_env", "TASK_SIZES", "SIZE_IDS", "size_id", "preset_name"]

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

# The therapy tasks at other lesion sizes (issue 34): each task's id at n0 = 100 cells, and a registered id per
# larger size, e.g. "tissue_env/TherapyToxicity-n400-v0" = the toxicity task with n0 = 400.  Every observation,
# reward and end rule of the tasks is per cell fraction (n / n0, f, the resident loss, the marker per n0), so a
# policy acts at any size; a size id is its task with only n0 changed (gym.make(id, n0=...) gives any other).
# Not yet shown to discriminate: TherapyHidden-n1600-v0, where the reference set at 100 cells is not told apart
# from the best constant (+39.9 [-21.6, 101.4] on 20 validation patients, results/sizes_valid.md); every other
# size id's reference beats its best constant there (paired).  No size id has its own task card yet.
TASK_SIZES = (100, 400, 1600)
SIZE_IDS = {f"tissue_env/{card.id.removesuffix('-v0')}-n{n}-v0": (name, n)
            for name, card in TASK_CARDS.items() for n in TASK_SIZES[1:]}


def size_id(task: str, n0: int) -> str:
    """The registered id of a therapy task at a lesion size.

    :param task: a therapy task's name (``"toxicity"``) or its id.
    :param n0: the size, one of :data:`TASK_SIZES`.
    :returns: the id (at 100 cells, the task's own id).
    :raises ValueError: an unknown task or size.
    """
    name = ENV_IDS.get(task, task)
    if name not in TASK_CARDS:
        raise invalid("task", task, f"{list(TASK_CARDS)} or their ids")
    if n0 not in TASK_SIZES:
        raise invalid("n0", n0, f"{list(TASK_SIZES)} (other sizes: gym.make(id, n0=...))")
    if n0 == TASK_SIZES[0]:
        return f"tissue_env/{TASK_CARDS[name].id}"
    return next(i for i, (nm, n) in SIZE_IDS.items() if nm == name and n == n0)


def preset_name(task: str) -> str:
    """The preset name of a registered id, a size id or a preset name (returned as is).

    :param task: an id or a name.
    :returns: the preset name (a size id's task, e.g. ``"toxicity"``).
    """
    if task in SIZE_IDS:
        return SIZE_IDS[task][0]
    return ENV_IDS.get(task, task)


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
