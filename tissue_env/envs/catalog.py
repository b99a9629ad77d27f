"""The benchmark's therapy tasks in one place: their names, their ids, and
the best constant dose of each (the baseline every result is paired with).

:data:`THERAPY_TASKS` is the one list of task names (the keys of
:data:`tissue_env.envs.tasks.TASK_CARDS`); :func:`task_id` and
:func:`task_name` go between a name and its registered id.
:func:`best_constant` reads ``best_constants.json``, package data written by
the discrimination study (``python -m studies.tasks.discrimination``, which
chooses each task's constant on validation patients and writes
``results/discrimination.json`` beside it): an installed package and a
checkout give the same dose.
"""
from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from tissue_env._checks import invalid

from .tasks import TASK_CARDS

THERAPY_TASKS = tuple(TASK_CARDS)
BEST_CONSTANTS = "best_constants.json"


def task_id(task: str) -> str:
    """The registered id of a task.

    :param task: a name of :data:`THERAPY_TASKS` (``"toxicity"``) or of another registered preset
        (``"default"``), or a registered id, a size id included (returned as is).
    :returns: the id, e.g. ``"tissue_env/TherapyToxicity-v0"``.
    :raises ValueError: for anything else, naming what is allowed.
    """
    from . import ENV_IDS, SIZE_IDS, env_id

    if task in ENV_IDS or task in SIZE_IDS:
        return task
    try:
        return env_id(task)
    except ValueError:
        raise invalid('task', task,
                      f"{list(THERAPY_TASKS)}, another preset with an id "
                      f"({sorted(set(ENV_IDS.values()) - set(THERAPY_TASKS))}) or a registered id") from None


def task_name(task: str) -> str:
    """The preset name of a task or id (``task_name("tissue_env/TherapyToxicity-v0") == "toxicity"``).

    :param task: a task name or a registered id.
    :returns: the name.
    :raises ValueError: for anything else.
    """
    from . import SIZE_IDS, preset_name

    return preset_name(task) if task in SIZE_IDS else preset_name(task_id(task))


def _read(source) -> dict:
    try:
        saved = json.loads(source.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{source}: cannot be read as the best constants ({e})") from None
    if not isinstance(saved, dict):
        raise ValueError(f"{source}: holds a JSON {type(saved).__name__}; allowed: an object task -> entry")
    return saved


def best_constant(task: str) -> list[float]:
    """The best constant dose of a task's grid, chosen on the validation patients.

    :param task: a name of :data:`THERAPY_TASKS` or its id.
    :returns: one dose in [0, 1] per therapy.
    :raises ValueError: for a task without a benchmark entry, or a broken package-data file (naming it).
    """
    name = task_name(task)
    source = resources.files(__package__) / BEST_CONSTANTS
    saved = _read(source)
    if name not in saved:
        raise ValueError(f"task {name!r} has no best constant in {source}; allowed: {sorted(saved)}")
    dose = saved[name].get("best_constant") if isinstance(saved[name], dict) else None
    from .presets import preset

    k = len(preset(name).therapies)
    if not (isinstance(dose, list) and len(dose) == k and all(isinstance(d, (int, float)) and 0 <= d <= 1
                                                              for d in dose)):
        raise invalid(f"{source}: {name}.best_constant", dose, f"{k} doses in [0, 1]")
    return [float(d) for d in dose]


def write_best_constants(rows: dict, path) -> Path:
    """Write the best constants (the discrimination study's choice) for :func:`best_constant`, whole
    (:func:`tissue_env._files.write_text`: a temporary name, then a rename).

    :param rows: ``{name: {"best_constant": [...], "chosen_on": str, "command": str}}``.
    :param path: where: the checkout's ``tissue_env/envs/best_constants.json`` (the study passes it; the
        package never writes into itself).
    :returns: the path written.
    """
    from .._files import write_text

    path = Path(path)
    write_text(path, json.dumps(rows, indent=1, sort_keys=True) + "\n")
    return path
