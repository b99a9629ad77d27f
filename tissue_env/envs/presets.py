"""Named presets of :class:`~.config.TherapyConfig` (the sanity presets here, the tasks in :mod:`.tasks`)
and :func:`preset`, which applies a fidelity level (:data:`~.config.FIDELITY`) and overrides."""
from __future__ import annotations

from tissue_env._checks import invalid

from ..sim.scenes import resident
from .clinic import Therapy
from .config import FIDELITY, TherapyConfig, check_fields


def _presets():
    return {
        "default": {},
        "symmetric": {"action": "symmetric"},
        "discrete": {"action": "discrete"},
        "image": {"observation": "dict", "action": "symmetric"},  # image + vector: CNN policies and scripted agents
        "liquid": {"resident": resident("liquid"), "mutant": resident("liquid", a0=0.8)},
        # small and quick, for smoke tests and tutorials: one helpful and one harmful therapy, so that a
        # learner has to find out which is which (an untrained policy doses both by half)
        "easy": {"n0": 40, "f0": 0.25, "horizon": 40, "warmup": 1.0, "action": "symmetric",
                 "therapies": (Therapy("raise_a0", {"a0": 0.5}, selectivity=1.0, cost=0.02),
                               Therapy("feed_mutant", {"a0": -0.3}, selectivity=1.0, cost=0.02))},
    }


def _all_presets():
    from .tasks import task_presets

    return {**_presets(), **task_presets()}


def preset_names():
    """Every preset's name (the sanity presets, then the tasks').

    :returns: a tuple of names.
    """
    return tuple(_all_presets())


def preset(name="default", fidelity="reference", **overrides) -> TherapyConfig:
    """The named preset (see ``PRESETS``; a registered id such as ``"tissue_env/TherapyCollateral-v0"``
    names its preset) at a fidelity level (:data:`FIDELITY`) with ``overrides`` applied (after the level's).

    :param name: a preset name (``PRESETS``), a registered id, or a size id (``SIZE_IDS``: the task at n0 cells).
    :param fidelity: a level of :data:`FIDELITY`: ``"reference"``, ``"fast"`` or ``"faster"``.
    :param overrides: TherapyConfig fields.
    :returns: the validated :class:`~tissue_env.envs.TherapyConfig`.
    :raises ValueError: for an unknown preset or level, or an invalid field.
    :raises UnknownFieldError: for an override that names no TherapyConfig field.
    """
    from . import ENV_IDS, SIZE_IDS

    p = _all_presets()
    if isinstance(name, str) and name in SIZE_IDS:   # a task at another size: n0 set before the overrides
        name, n0 = SIZE_IDS[name]
        overrides = {"n0": n0, **overrides}
    name = ENV_IDS.get(name, name) if isinstance(name, str) else name
    if name not in p:
        raise invalid('preset', name, f'a preset name {list(p)} or a registered id {list(ENV_IDS)}')
    if fidelity not in FIDELITY:
        raise invalid("fidelity", fidelity, f"{list(FIDELITY)}")
    check_fields(overrides)
    kw = dict(p[name])
    lv = dict(FIDELITY[fidelity])
    if "dt_factor" in lv:
        kw["dt"] = lv.pop("dt_factor") * kw.get("dt", TherapyConfig.__dataclass_fields__["dt"].default)
    return TherapyConfig(**{**kw, **lv, **overrides})
