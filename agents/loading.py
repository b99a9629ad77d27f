"""Loading Stable-Baselines3 models saved by the project's training scripts (or by RL Zoo), checked.

:func:`load_sb3` reads a model ``.zip``, its sidecar ``<name>.json`` (``final.json`` beside ``final.zip``:
the algorithm, the env, the frozen observation statistics of a VecNormalize run as ``obs_norm``) and a
``vecnormalize.pkl`` where one was saved beside the model (RL Zoo: ``<log>/<env>.zip`` with
``<log>/<env>/vecnormalize.pkl``; SB3's CheckpointCallback: ``<prefix>_vecnormalize_<N>_steps.pkl`` next to
``<prefix>_<N>_steps.zip``).  Every broken file (missing, a directory, truncated or not a model, unreadable or
malformed JSON, an unknown algorithm, statistics of the wrong shape, negative variance or NaN) raises
:class:`ModelFileError`, a ValueError naming the file and what is wrong, before torch sees anything; a model
trained behind VecNormalize never loads without its statistics.

Trust (docs/trust.md): an SB3 model ``.zip`` must be trusted as code: SB3's ``load`` unpickles (cloudpickle)
parts of it (the policy class, the spaces, the schedules), and a crafted one runs what it holds; the checks
here find broken files, not hostile ones.  A ``vecnormalize.pkl`` is a pickle too: it is read only with
``trust_pickles=True``; without it the statistics come from the sidecar's ``obs_norm`` (JSON, checked), and a
model whose statistics exist only as a pickle is refused with a message saying so.
"""
from __future__ import annotations

import json
import math
import pickle
import re
from pathlib import Path

import numpy as np

from tissue_env._checks import invalid
from tissue_env._files import ModelFileError
from tissue_env._files import check_model_zip as _check_zip

NORM = "-norm"   # the zoo's label of an algorithm trained behind VecNormalize (tissue_env.training.zoo.NORM)
STATS_KEYS = ("mean", "var", "epsilon", "clip_obs")


def _model_path(path):
    p = Path(path)
    if p.is_dir():
        hint = f" ({p / 'final.zip'} is one)" if (p / "final.zip").is_file() else ""
        raise ModelFileError(f"{p} is a directory; allowed: a model .zip saved by SB3's model.save(){hint}")
    if p.is_file():
        return p
    if p.suffix != ".zip" and p.with_name(p.name + ".zip").is_file():   # SB3 accepts the name without .zip
        return p.with_name(p.name + ".zip")
    raise ModelFileError(f"{p}: no such file; allowed: a model .zip saved by SB3's model.save()")


def _read_meta(p):
    """(sidecar path, its JSON object or None when there is none)."""
    mp = p.with_suffix(".json")
    if not mp.exists():
        return mp, None
    try:
        text = mp.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ModelFileError(f"{mp}: cannot be read: {e}") from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise ModelFileError(f"{mp}: not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{mp}: holds a JSON {type(meta).__name__}; allowed: an object with 'algo' (and "
                             f"'env', 'obs_norm', ...)")
    return mp, meta


def algorithm(name, where="algo"):
    """The SB3 (or sb3_contrib) algorithm class called ``name``; ValueError naming ``where`` it came from."""
    from stable_baselines3.common.base_class import BaseAlgorithm

    err = ModelFileError if where != "algo" else ValueError
    allowed = "an algorithm of stable_baselines3 (PPO, SAC, ...) or of sb3_contrib (RecurrentPPO, ...)"
    if not isinstance(name, str) or not name.isidentifier() or name.startswith("_"):
        raise invalid(where, name, allowed, error=err)
    import stable_baselines3 as sb3

    cls = getattr(sb3, name, None)
    if cls is None:
        try:
            import sb3_contrib
        except ModuleNotFoundError:
            sb3_contrib = None
        cls = getattr(sb3_contrib, name, None) if sb3_contrib is not None else None
        if cls is None:
            raise err(f"{where} = {name!r} is invalid; allowed: {allowed}"
                      + ("" if sb3_contrib is not None else " (pip install sb3-contrib)"))
    if not (isinstance(cls, type) and issubclass(cls, BaseAlgorithm)):
        raise err(f"{where} = {name!r} is invalid (not an algorithm class); allowed: {allowed}")
    return cls


def vecnormalize_candidates(p):
    """Where a VecNormalize's statistics may lie for model ``p``, in order: SB3's CheckpointCallback's sibling
    (``<prefix>_vecnormalize_<N>_steps.pkl``), RL Zoo's ``<dir>/<stem>/vecnormalize.pkl`` (beside the final
    ``<dir>/<env>.zip``), ``<dir>/vecnormalize.pkl``; else every ``<dir>/*/vecnormalize.pkl`` (RL Zoo's
    ``best_model.zip`` and checkpoints sit beside the ``<env>/`` folder)."""
    d = p.parent
    m = re.fullmatch(r"(.*)_(\d+)_steps", p.stem)
    first = ([d / f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl"] if m else []) + [
        d / p.stem / "vecnormalize.pkl", d / "vecnormalize.pkl"]
    for c in first:
        if c.is_file():
            return [c]
    return sorted(c for c in d.glob("*/vecnormalize.pkl") if c.is_file())


def _stats_from_pkl(pkl):
    """The observation statistics of a pickled VecNormalize (None if it did not normalise observations).
    Unpickling runs whatever the file holds: called only for a file the caller trusts (``trust_pickles``)."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        with open(pkl, "rb") as fh:
            vn = pickle.load(fh)   # SB3's own format; trusted by the caller (load_sb3's trust_pickles)
    except Exception as e:
        raise ModelFileError(f"{pkl}: cannot be read as SB3's VecNormalize: {type(e).__name__}: {e}") from None
    if not isinstance(vn, VecNormalize):
        raise ModelFileError(f"{pkl}: holds a {type(vn).__name__}; allowed: a VecNormalize saved by its save()")
    if not vn.norm_obs:
        return None
    if isinstance(vn.obs_rms, dict):
        raise ModelFileError(f"{pkl}: normalises a Dict observation ({sorted(vn.obs_rms)}); load_sb3 applies the "
                             f"statistics of a Box observation only")
    return {"mean": vn.obs_rms.mean, "var": vn.obs_rms.var, "epsilon": vn.epsilon, "clip_obs": vn.clip_obs}


def check_stats(stats, shape, where):
    """The statistics as NormalizedObservations takes them (float64 arrays of ``shape``, finite, var >= 0,
    epsilon and clip_obs finite and > 0), or ModelFileError naming ``where`` they came from."""
    if not isinstance(stats, dict):
        raise invalid(where, stats, f'an object with {list(STATS_KEYS)}', width=80, error=ModelFileError)
    unknown = sorted(set(stats) - set(STATS_KEYS))
    if unknown or "mean" not in stats or "var" not in stats:
        raise ModelFileError(f"{where}: keys {sorted(stats)} are invalid; allowed: 'mean' and 'var', optionally "
                             f"'epsilon' and 'clip_obs'")
    out = {}
    for k in ("mean", "var"):
        try:
            a = np.asarray(stats[k], dtype=np.float64)
        except (TypeError, ValueError):
            raise ModelFileError(f"{where}.{k} is invalid: not an array of numbers") from None
        if a.shape != tuple(shape):
            raise ModelFileError(f"{where}.{k} has shape {a.shape}; allowed: the model's observation shape "
                                 f"{tuple(shape)}")
        bad = np.flatnonzero(~np.isfinite(a) | ((a < 0) if k == "var" else False))
        if bad.size:
            i = int(bad[0])
            raise ModelFileError(f"{where}.{k}[{i}] = {float(a.flat[i])!r} is invalid; allowed: a finite number"
                                 + (" >= 0 (a variance)" if k == "var" else ""))
        out[k] = a
    for k, default in (("epsilon", 1e-8), ("clip_obs", 10.0)):
        v = stats.get(k, default)
        ok = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
        if not (ok and math.isfinite(v) and v > 0):
            raise invalid(f'{where}.{k}', v, 'a finite number > 0', error=ModelFileError)
        out[k] = float(v)
    return out


PICKLE_NOTE = ("a pickle: unpickling it runs any code it holds, so load_sb3 reads it only with trust_pickles=True "
               "(pass that if you trust this file as you trust the model .zip, which SB3 unpickles too; docs/trust.md)")


# RL Zoo's names of the algorithms (rl_zoo3.utils.ALGOS) -> the SB3 / sb3_contrib class names
RL_ZOO_ALGOS = {"a2c": "A2C", "ddpg": "DDPG", "dqn": "DQN", "ppo": "PPO", "sac": "SAC", "td3": "TD3", "ars": "ARS",
                "crossq": "CrossQ", "qrdqn": "QRDQN", "tqc": "TQC", "trpo": "TRPO", "ppo_lstm": "RecurrentPPO"}


def _safe_yaml(path):
    """RL Zoo's ``args.yml`` read without running code: PyYAML's SafeLoader, plus the one Python tag RL Zoo
    writes (``!!python/object/apply:collections.OrderedDict`` of key-value pairs), read as a plain dict.  Any
    other Python tag is refused (RL Zoo's own ``enjoy`` reads these files with ``yaml.UnsafeLoader``)."""
    try:
        import yaml
    except ModuleNotFoundError:
        raise ModelFileError(f"{path}: reading RL Zoo's run files needs PyYAML (pip install 'tissue_env[rl]'); "
                             f"or pass algo=") from None

    class Loader(yaml.SafeLoader):
        pass

    def ordered(loader, node):
        pairs = loader.construct_sequence(node, deep=True)
        if len(pairs) != 1 or not isinstance(pairs[0], list) or not all(
                isinstance(kv, list) and len(kv) == 2 and isinstance(kv[0], str) for kv in pairs[0]):
            raise yaml.constructor.ConstructorError(None, None, "an OrderedDict that is not key-value pairs",
                                                    node.start_mark)
        return dict(pairs[0])

    Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered)
    try:
        return yaml.load(path.read_text(), Loader=Loader)   # noqa: S506  SafeLoader subclass: no code runs
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise ModelFileError(f"{path}: cannot be read as RL Zoo's args.yml ({type(e).__name__}: "
                             f"{str(e)[:200]}); allowed: the file rl_zoo3.train writes, read without running "
                             f"code (docs/trust.md), or pass algo=") from None


def rl_zoo_args(p):
    """The ``args.yml`` RL Zoo wrote for the run of model ``p``, or None where there is none.

    RL Zoo saves ``<log>/<algo>/<env>_<n>/<env>.zip`` (also ``best_model.zip``, ``rl_model_<N>_steps.zip``)
    beside ``<env>_<n>/<env>/args.yml`` and ``config.yml``.

    :param p: the model's path.
    :returns: ``(path of args.yml, its content as a dict)`` or None.
    :raises ModelFileError: the file is unreadable, holds code tags, or is not a mapping.
    """
    d = p.parent
    found = [d / p.stem / "args.yml"] if (d / p.stem / "args.yml").is_file() else sorted(
        c for c in d.glob("*/args.yml") if c.is_file())
    if not found:
        return None
    if len(found) > 1:
        raise ModelFileError(f"{p}: several RL Zoo args.yml beside it ({[str(c) for c in found]}); pass algo=")
    args = _safe_yaml(found[0])
    if not isinstance(args, dict):
        raise ModelFileError(f"{found[0]}: holds a YAML {type(args).__name__}; allowed: RL Zoo's mapping of the "
                             f"train command's arguments")
    return found[0], args


def _rl_zoo_algorithm(p):
    """The algorithm class named by RL Zoo's ``args.yml`` for model ``p`` (None: no RL Zoo run files)."""
    got = rl_zoo_args(p)
    if got is None:
        return None
    where, args = got
    name = args.get("algo")
    if name not in RL_ZOO_ALGOS:
        raise invalid(f'{where}: algo', name, f"one of RL Zoo's {sorted(RL_ZOO_ALGOS)}", error=ModelFileError)
    return algorithm(RL_ZOO_ALGOS[name], f"{where}: algo")


def load_sb3(path, algo=None, device="cpu", env=None, vecnormalize=None, trust_pickles=False):
    """Load a Stable-Baselines3 model saved by python -m tissue_env.training.sb3,
    python -m tissue_env.training.zoo or RL Zoo.  ``algo`` (e.g. "PPO") is read
    from the sidecar ``<path>.json`` when not given, or from RL Zoo's own
    ``args.yml`` (:func:`rl_zoo_args`, read without running code).  With ``env`` (an env,
    or a registered id), the model's observation and action spaces must
    equal the env's: a model trained on ``TherapySymmetric-v0`` (actions in
    [-1, 1]) would otherwise act on ``Therapy-v0`` with its actions taken as
    doses.

    Normalisation: a model trained behind VecNormalize acts on raw
    observations through :class:`NormalizedObservations`, with the
    statistics of ``obs_norm`` in the sidecar or of a ``vecnormalize.pkl``
    saved beside the model (``vecnormalize``: its path; default: looked for
    where RL Zoo and SB3's CheckpointCallback put it,
    :func:`vecnormalize_candidates`).  Both present must agree; a model
    labelled ``-norm`` without either is refused.  Every broken file raises
    :class:`ModelFileError` naming it.  Needs the ``rl`` extra.

    Trust: the model ``.zip`` must be trusted (SB3 unpickles parts of it: a crafted one runs code).  A
    ``vecnormalize.pkl`` is unpickled only with ``trust_pickles=True``: without it, statistics in the
    sidecar's ``obs_norm`` are used and a pickle beside the model is not opened; a model whose statistics
    are only in a pickle is refused (ModelFileError saying to pass ``trust_pickles=True``).

    :param path: the model ``.zip`` (the name without ``.zip`` too).
    :param algo: the algorithm's name (default: the sidecar's ``algo``, else RL Zoo's ``args.yml``).
    :param device: torch's device for the policy.
    :param env: an env or a registered id whose spaces the model must have.
    :param vecnormalize: the path of the VecNormalize statistics (a pickle; needs ``trust_pickles``).
    :param trust_pickles: read a ``vecnormalize.pkl`` (runs any code in it); default False.
    :returns: the model, or a :class:`NormalizedObservations` around it.
    :raises ModelFileError: a file is missing, broken or inconsistent, or statistics exist only as a pickle
        and ``trust_pickles`` is False; the message names the file."""
    try:
        import stable_baselines3  # noqa: F401
    except ModuleNotFoundError:
        raise ModuleNotFoundError("load_sb3 needs stable-baselines3: install the 'rl' extra "
                                  "(pip install 'tissue_env[rl]')") from None
    from . import NormalizedObservations, check_spaces

    p = _model_path(path)
    mp, meta = _read_meta(p)
    cls = _algorithm_of(p, mp, meta, algo)
    _check_zip(p)
    try:
        model = cls.load(p, device=device)
    except ImportError:
        raise
    except Exception as e:   # the zip's content is not a model of this algorithm
        raise ModelFileError(f"{p}: SB3 could not load it as {cls.__name__}: {type(e).__name__}: {e}") from e
    if env is not None:
        trained_on = meta.get("env") if meta is not None and isinstance(meta.get("env"), str) else None
        check_spaces(model, env, trained_on=trained_on)
    stats = _statistics(p, mp, meta, model.observation_space.shape, vecnormalize, trust_pickles)
    return NormalizedObservations(model, **stats) if stats is not None else model


def _algorithm_of(p, mp, meta, algo):
    """The algorithm class of model ``p``: ``algo`` where given, else RL Zoo's ``args.yml`` where there is no
    sidecar, else the sidecar's ``sb3_algo`` / ``algo`` (the zoo's "PPO-norm" is SB3's PPO).

    :param p: the model's path.
    :param mp: the sidecar's path.
    :param meta: the sidecar's content, or None.
    :param algo: the caller's algorithm name, or None.
    :returns: the SB3 (or sb3_contrib) class.
    :raises ModelFileError: nothing names the algorithm, or what names it is invalid (naming the file).
    """
    if algo is not None:
        return algorithm(algo)
    if meta is None:
        zoo_cls = _rl_zoo_algorithm(p)
        if zoo_cls is not None:
            return zoo_cls
        raise ModelFileError(f"{p}: the algorithm is unknown: no sidecar {mp} and no RL Zoo args.yml beside it; "
                             f"pass algo='PPO' (or the algorithm used)")
    key = "sb3_algo" if "sb3_algo" in meta else "algo"
    if key not in meta:
        raise ModelFileError(f"{mp}: no 'algo' key (keys {sorted(meta)}); allowed: 'algo' naming the "
                             f"algorithm, or pass algo='PPO' (or the algorithm used)")
    name = meta[key]
    if key == "algo" and isinstance(name, str) and name.endswith(NORM):   # the zoo's "PPO-norm": SB3's PPO
        name = name[: -len(NORM)]
    return algorithm(name, f"{mp}: {key}")


def _statistics(p, mp, meta, shape, vecnormalize, trust_pickles):
    """The observation statistics model ``p`` acts through (None: raw observations), from the sidecar's
    ``obs_norm`` and / or a ``vecnormalize.pkl`` (read only when trusted); both present must agree.

    :param p: the model's path.
    :param mp: the sidecar's path.
    :param meta: the sidecar's content, or None.
    :param shape: the model's observation shape.
    :param vecnormalize: the caller's path of the statistics pickle, or None (looked for).
    :param trust_pickles: whether a pickle may be opened.
    :returns: the statistics as :class:`NormalizedObservations` takes them, or None.
    :raises ModelFileError: statistics broken, inconsistent, only in a pickle without ``trust_pickles``, or
        missing for a model labelled ``-norm``.
    """
    labelled = None   # the '-norm' label that says the model was trained behind VecNormalize
    if meta is not None:
        labelled = next((f"{k} = {meta[k]!r}" for k in ("algo", "label", "sb3_algo")
                         if isinstance(meta.get(k), str) and meta[k].endswith(NORM)), None)
    stats, source = None, None
    if meta is not None and meta.get("obs_norm") is not None:
        stats, source = check_stats(meta["obs_norm"], shape, f"{mp}: obs_norm"), mp
    if vecnormalize is not None:
        pkls = [Path(vecnormalize)]
        if not pkls[0].is_file():
            raise ModelFileError(f"vecnormalize = {str(vecnormalize)!r}: no such file")
    elif stats is not None and not trust_pickles:
        pkls = []   # the sidecar's statistics: a pickle beside the model is not opened
    else:
        pkls = vecnormalize_candidates(p)
    if len(pkls) > 1:
        raise ModelFileError(f"{p}: several VecNormalize statistics beside it ({[str(c) for c in pkls]}); pass "
                             f"vecnormalize= the one it was trained with")
    if pkls and not trust_pickles:
        raise ModelFileError(f"{pkls[0]}: the VecNormalize statistics of {p.name} are {PICKLE_NOTE}"
                             + ("" if stats is not None else f"; or write them as obs_norm in {mp}"))
    if pkls:
        found = _stats_from_pkl(pkls[0])
        if found is not None:
            found = check_stats(found, shape, str(pkls[0]))
            if stats is not None and not all(np.array_equal(stats[k], found[k]) for k in STATS_KEYS):
                raise ModelFileError(f"{mp}: obs_norm and {pkls[0]} hold different statistics; allowed: one set "
                                     f"(which was the model trained with?)")
            stats, source = found, pkls[0]
        elif stats is None:
            source = pkls[0]   # a VecNormalize of rewards only: the observations are the model's as they are
    if stats is None and source is None and labelled is not None:
        raise ModelFileError(f"{mp}: {labelled} says the model was trained behind VecNormalize, but no statistics "
                             f"are there: no obs_norm in it and no vecnormalize.pkl beside {p.name}; refusing to "
                             f"act on raw observations")
    return stats
