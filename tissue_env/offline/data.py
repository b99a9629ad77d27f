"""Datasets of logged treatments in Minari's format.

One dataset per task and behaviour policy (:data:`agents.behaviour.BEHAVIOURS`),
id ``tissue_env/<task>/<behaviour>-v0``, made on training patients
(``patients="train"``: episode ``i`` is ``reset(seed=i)``, whose patient is a
draw from ``TRAIN_SEEDS``) at the ``faster`` fidelity.  Besides the env's own
infos (stable keys: ``reason``, ``doses``, ``f``, ...), every step's info
carries what importance sampling needs:

- ``behaviour_prob``: the probability the behaviour gave the action it took
  (NaN in the reset entry, which has no action);
- ``action_index``: the action's index on the dose grid (-1 at reset);
- ``clinician``: who prescribed (the mixture's clinician, 0 otherwise);
- ``patient``: the patient's seed (a member of ``TRAIN_SEEDS``).

Minari stores ``infos`` with one entry per observation: entry ``t + 1`` is
the info of step ``t`` (entry 0 the reset's), so the probability of action
``t`` is ``infos["behaviour_prob"][t + 1]``.
"""
from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from tissue_env._checks import invalid

from ..envs.catalog import THERAPY_TASKS as TASKS  # noqa: F401  (the one task list)
from ..envs.catalog import task_id, task_name  # noqa: F401

FIDELITY = "faster"
EXTRA_INFO = ("behaviour_prob", "action_index", "clinician", "patient")


def dataset_id(task: str, behaviour: str) -> str:
    """The Minari id of a task's dataset of one behaviour, e.g. ``tissue_env/toxicity/mixture-v0``.

    :param task: a task name or id.
    :param behaviour: the behaviour's name.
    :returns: the id.
    """
    return f"tissue_env/{task_name(task)}/{behaviour}-v0"


def make_env(task: str, fidelity: str = FIDELITY, **overrides):
    """``gym.make`` of the task's id (its spec names the id and the overrides, which Minari records).

    :param task: a task name or id.
    :param fidelity: the fidelity level.
    :param overrides: TherapyConfig fields.
    :returns: the env.
    """
    import gymnasium as gym

    from .. import envs  # noqa: F401  (registers the ids)

    return gym.make(task_id(task), fidelity=fidelity, **overrides)


@contextmanager
def minari_root(root):
    """Minari reads its datasets' folder from ``MINARI_DATASETS_PATH``: set it to ``root`` for the block.

    :param root: the datasets' folder.
    """
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def record_episode(env, policy, seed: int) -> dict:
    """One logged episode of ``policy`` (a :class:`agents.behaviour.Behaviour`) from ``env.reset(seed=seed)``:
    arrays of observations (T + 1), actions (T), rewards, terminations, truncations, and infos (T + 1 per key).

    :param env: the env (its patients drawn by ``seed``).
    :param policy: the behaviour, with ``last_p``, ``last_index`` and ``last_clinician`` after each ``predict``.
    :param seed: the reset seed.
    :returns: the episode: observations, actions, rewards, terminations, truncations and infos (behaviour
        probability and grid index per step).
    """
    obs, info = env.reset(seed=int(seed))
    patient = int(env.unwrapped.patient)
    observations, actions, rewards, terms, truncs = [obs], [], [], [], []
    infos = [dict(info, behaviour_prob=math.nan, action_index=-1, clinician=-1, patient=patient)]
    state, start = None, True
    while True:
        a, state = policy.predict(obs, state, np.array([start]))
        start = False
        p = float(policy.last_p[0][policy.last_index[0]])
        extra = dict(behaviour_prob=p, action_index=int(policy.last_index[0]),
                     clinician=int(policy.last_clinician[0]), patient=patient)
        obs, r, term, trunc, info = env.step(a)
        observations.append(obs)
        actions.append(np.asarray(a, np.float32))
        rewards.append(float(r))
        terms.append(bool(term))
        truncs.append(bool(trunc))
        infos.append(dict(info, **extra))
        if term or trunc:
            break
    keys = infos[0].keys()
    return {"seed": int(seed), "observations": np.array(observations, np.float32),
            "actions": np.array(actions, np.float32), "rewards": np.array(rewards, np.float64),
            "terminations": np.array(terms), "truncations": np.array(truncs),
            "infos": {k: _stack([i[k] for i in infos]) for k in keys}}


def _stack(values):
    if isinstance(values[0], str):   # HDF5 keeps bytes, not numpy's unicode
        return np.array([v.encode() for v in values], dtype="S")
    return np.asarray(values)


_JOB = None


def _work(seeds):
    task, make_policy, fidelity = _JOB
    env = make_env(task, fidelity, patients="train")
    pol = make_policy(env.unwrapped.config)
    out = [record_episode(env, pol, s) for s in seeds]
    env.close()
    return out


def generate(task: str, make_policy, episodes: int = 1000, workers: int = 2, fidelity: str = FIDELITY,
             progress: bool = True, first_seed: int = 0):
    """Log a behaviour policy's episodes on a task's training patients.

    The caller brings the policy (as Minari's ``DataCollector`` does): this package never imports the
    policies it records (``agents.behaviour_policy`` makes the offline track's clinics).

    :param task: a task name (``"toxicity"``) or its registered id.
    :param make_policy: ``make_policy(config) -> policy``, called once per worker with the env's
        ``TherapyConfig``; the policy answers SB3's ``predict`` and, after each call, holds ``last_p`` (the
        distribution it sampled from), ``last_index`` (the sampled grid index) and ``last_clinician``, as
        ``agents.Behaviour`` does.
    :param episodes: how many episodes.
    :param workers: forked worker processes (1: in this process).
    :param fidelity: the env's fidelity level.
    :param progress: show a progress bar.
    :param first_seed: the first episode's reset seed (episodes use ``first_seed .. first_seed + episodes - 1``).
    :returns: the episodes, in seed order, as :func:`record_episode` dicts.
    """
    global _JOB
    from tqdm import tqdm

    if not callable(make_policy):
        raise invalid('make_policy', make_policy,
                      "a callable config -> policy (e.g. lambda cfg: agents.behaviour_policy(task_id, 'mixture', cfg))")
    seeds = list(range(first_seed, first_seed + episodes))
    chunk = 10
    chunks = [seeds[i:i + chunk] for i in range(0, len(seeds), chunk)]
    _JOB = (task, make_policy, fidelity)
    bar = tqdm(total=len(seeds), desc=f"{task_name(task)}", unit="ep", disable=not progress)
    out = []
    try:
        if workers <= 1 or "fork" not in mp.get_all_start_methods():
            for c in chunks:
                out.extend(_work(c))
                bar.update(len(c))
        else:
            from .._workers import fork_pool

            with fork_pool(workers) as pool:
                for eps in pool.imap(_work, chunks):
                    out.extend(eps)
                    bar.update(len(eps))
    finally:
        bar.close()
        _JOB = None
    return out


def episode_steps(config) -> int:
    """The most control steps an episode of ``config`` can take (its horizon over its control interval).

    :param config: a ``TherapyConfig``.
    :returns: an integer, recorded as the dataset env spec's ``max_episode_steps`` (d3rlpy's ``get_minari``
        and Gymnasium's ``TimeLimit`` need an integer there; the env truncates at its horizon itself).
    """
    return int(math.ceil(config.horizon / config.control_interval - 1e-9))


def write_dataset(episodes, task: str, behaviour: str, root, fidelity: str = FIDELITY, description=None):
    """Write the episodes as the Minari dataset :func:`dataset_id` under ``root`` (replacing one there).

    :param episodes: the episodes (:func:`record_episode` dicts).
    :param task: a task name or id.
    :param behaviour: the behaviour's name.
    :param root: the datasets' folder.
    :param fidelity: the fidelity the episodes were logged at.
    :param description: the dataset's description (default: one naming the task, behaviour and patients).
    :returns: the Minari dataset.
    """
    import dataclasses
    import warnings

    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    did = dataset_id(task, behaviour)
    env = make_env(task, fidelity, patients="train")
    spec = dataclasses.replace(env.spec, max_episode_steps=episode_steps(env.unwrapped.config))
    buffers = [EpisodeBuffer(id=i, seed=e["seed"], observations=e["observations"], actions=e["actions"],
                             rewards=list(e["rewards"]), terminations=list(e["terminations"]),
                             truncations=list(e["truncations"]), infos=e["infos"])
               for i, e in enumerate(episodes)]
    with minari_root(root):
        try:
            minari.delete_dataset(did)
        except (FileNotFoundError, ValueError, OSError):
            pass
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # Minari's advice to give an eval_env and a longer description
            ds = minari.create_dataset_from_buffers(
                dataset_id=did, buffer=buffers, env=spec, observation_space=env.observation_space,
                action_space=env.action_space, algorithm_name=f"behaviour:{behaviour}",
                author="tissue_env", author_email="tissue_env@users.noreply.github.com",
                code_permalink="tissue_env/offline/data.py",
                description=description or (f"{behaviour} treatments of {task_name(task)} patients drawn from "
                                             f"TRAIN_SEEDS at fidelity {fidelity!r}; infos carry behaviour_prob, "
                                             f"action_index, clinician and patient"),
                requirements=["tissue_env"])
        write_checksums(task, behaviour, root)
    env.close()
    return ds


class DatasetFileError(ValueError):
    """A dataset file is missing, damaged (its size or SHA-256 is not the one recorded when it was written) or
    cannot be read as a Minari dataset; the message names the file and what is wrong."""


CHECKSUMS = "checksums.json"   # beside the dataset's data/ folder: what write_dataset wrote, file by file


def _sha256(p) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _file_records(task: str, behaviour: str, root) -> list:
    return [{"path": str(p.relative_to(root)), "bytes": p.stat().st_size, "sha256": _sha256(p)}
            for p in dataset_files(task, behaviour, root)]


def write_checksums(task: str, behaviour: str, root):
    """Record the size and SHA-256 of every file of the dataset in ``<root>/<dataset id>/checksums.json``
    (atomically), which :func:`load` checks.

    :param task: a task name or id.
    :param behaviour: the behaviour's label.
    :param root: the Minari datasets folder.
    :returns: the records written (a list of ``{"path", "bytes", "sha256"}``, paths relative to ``root``).
    """
    from .._files import write_json

    recs = _file_records(task, behaviour, root)
    write_json(Path(root) / dataset_id(task, behaviour) / CHECKSUMS,
               {"schema": "tissue_env.offline_checksums/1", "dataset_id": dataset_id(task, behaviour),
                "files": recs}, indent=1)
    return recs


def _recorded(task: str, behaviour: str, root, manifest):
    """(where the checksums come from, their file records): the manifest's entry of the dataset when
    ``manifest`` (a path, the manifest's object or one entry) lists it, else the dataset's checksums.json."""
    did = dataset_id(task, behaviour)
    if manifest is not None:
        where = manifest if isinstance(manifest, (str, os.PathLike)) else "the manifest given"
        if isinstance(manifest, (str, os.PathLike)):
            if Path(manifest).exists():
                try:
                    manifest = json.loads(Path(manifest).read_text())
                except (OSError, ValueError) as e:
                    raise DatasetFileError(f"{where}: cannot be read as the datasets' manifest "
                                           f"({type(e).__name__}: {str(e)[:200]})") from None
            else:
                manifest = {}
        entry = manifest.get("datasets", {}).get(did) if isinstance(manifest, dict) and "datasets" in manifest \
            else manifest
        if isinstance(entry, dict) and "files" in entry:
            return f"{where} (entry {did})", entry["files"]
    side = Path(root) / did / CHECKSUMS
    if not side.exists():
        raise DatasetFileError(f"{Path(root) / did}: no checksums to check it against (no {CHECKSUMS}, and no "
                               f"manifest entry given); allowed: a dataset written by tissue_env.offline.data "
                               f"(which records them), manifest= the manifest listing it, or verify=False for "
                               f"a dataset you trust as it is (docs/trust.md)")
    try:
        rec = json.loads(side.read_text())
        files = rec["files"]
        if not isinstance(files, list):
            raise TypeError(f"files is a {type(files).__name__}")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DatasetFileError(f"{side}: cannot be read as the dataset's checksums ({type(e).__name__}: "
                               f"{str(e)[:200]}); make the dataset again") from None
    return str(side), files


def verify(task: str, behaviour: str, root, manifest=None) -> list:
    """Check every file of a dataset against the size and SHA-256 recorded when it was written.

    :param task: a task name or id.
    :param behaviour: the behaviour's label.
    :param root: the Minari datasets folder.
    :param manifest: the manifest listing the dataset (``results/offline_manifest.json``: a path, its object
        or the dataset's entry); where it does not list the dataset, the dataset's own ``checksums.json``.
    :returns: the paths checked.
    :raises DatasetFileError: a recorded file is missing or differs, a file is not recorded, or there are no
        checksums; the message names the file.
    """
    root = Path(root)
    where, files = _recorded(task, behaviour, root, manifest)
    listed = set()
    for f in files:
        try:
            p, size, sha = root / f["path"], int(f["bytes"]), str(f["sha256"])
        except (KeyError, TypeError, ValueError):
            raise DatasetFileError(f"{where}: a record {f!r:.120} is invalid; allowed: "
                                   f"{{'path', 'bytes', 'sha256'}}") from None
        listed.add(p)
        if not p.is_file():
            raise DatasetFileError(f"{p}: missing (recorded in {where})")
        if p.stat().st_size != size:
            raise DatasetFileError(f"{p}: {p.stat().st_size} bytes where {where} records {size}: truncated or "
                                   f"changed since it was written; make the dataset again")
        if _sha256(p) != sha:
            raise DatasetFileError(f"{p}: its SHA-256 is not the one {where} records: corrupt or changed since "
                                   f"it was written; make the dataset again")
    extra = [p for p in dataset_files(task, behaviour, root) if p not in listed]
    if extra or not listed:
        raise DatasetFileError(f"{extra[0] if extra else root / dataset_id(task, behaviour)}: "
                               f"{'not recorded in ' + where if extra else 'no files recorded in ' + where}; "
                               f"allowed: the files written with the dataset")
    return sorted(listed)


def load(task: str, behaviour: str, root, manifest=None, verify_files: bool = True):
    """The Minari dataset of ``task`` and ``behaviour`` under ``root``, its files checked first.

    Trust (docs/trust.md): Minari reads JSON (metadata, spaces, the env spec, which is not made) and HDF5
    arrays (h5py): nothing in a dataset runs code.  The checksums find damaged files (a truncated or
    bit-flipped HDF5 file, edited metadata), which Minari would read as wrong numbers or fail on without
    naming the file; they prove where a dataset came from only when ``manifest`` is a manifest you trust.

    :param task: a task name or id.
    :param behaviour: the behaviour's label.
    :param root: the Minari datasets folder.
    :param manifest: see :func:`verify`.
    :param verify_files: check the files (:func:`verify`) before Minari reads them.
    :returns: a ``minari.MinariDataset``.
    :raises DatasetFileError: a file fails :func:`verify`, or Minari cannot read the dataset; the message
        names the file.
    """
    import minari

    if verify_files:
        verify(task, behaviour, root, manifest)
    folder = Path(root) / dataset_id(task, behaviour) / "data"
    with minari_root(root):
        try:
            ds = minari.load_dataset(dataset_id(task, behaviour))
            ds.total_episodes   # noqa: B018  (reads the HDF5 file's header)
        except Exception as e:   # noqa: BLE001  h5py's OSError, json's, KeyError, AssertionError, ...
            raise DatasetFileError(f"{folder}: cannot be read as a Minari dataset ({type(e).__name__}: "
                                   f"{str(e)[:200]})") from None
    return ds


def dataset_files(task: str, behaviour: str, root):
    """The dataset's files under ``root`` (what Minari wrote; not :data:`CHECKSUMS`).

    :param task: a task name or id.
    :param behaviour: the behaviour's name.
    :param root: the datasets' folder.
    :returns: the files, sorted.
    """
    base = Path(root) / dataset_id(task, behaviour)
    return sorted(p for p in base.rglob("*") if p.is_file() and p != base / CHECKSUMS)


def manifest_entry(task: str, behaviour: str, root, episodes, seconds, workers, fidelity=FIDELITY):
    """The manifest's record of one dataset: its id, task, behaviour, fidelity, size, returns, how it was made
    and each file's size and SHA-256.

    :param task: a task name or id.
    :param behaviour: the behaviour's name.
    :param root: the datasets' folder.
    :param episodes: the episodes written.
    :param seconds: the wall time of their generation.
    :param workers: the worker processes used.
    :param fidelity: the fidelity level.
    :returns: the entry (a JSON-able dict).
    """
    steps = int(sum(len(e["rewards"]) for e in episodes))
    rets = np.array([e["rewards"].sum() for e in episodes])
    return {"dataset_id": dataset_id(task, behaviour), "task_id": task_id(task), "behaviour": behaviour,
            "fidelity": fidelity, "patients": "train", "episodes": len(episodes), "steps": steps,
            "return_mean": float(rets.mean()), "return_std": float(rets.std()),
            "seconds": round(float(seconds), 1), "workers": workers,
            "files": _file_records(task, behaviour, root)}


def make(task, behaviour, make_policy, root, episodes=1000, workers=2, fidelity=FIDELITY, progress=True):
    """Generate and write one dataset.

    :param task: a task name or id.
    :param behaviour: the behaviour's label, part of the dataset id (:func:`dataset_id`).
    :param make_policy: ``config -> policy``, as :func:`generate` takes it.
    :param root: the Minari datasets folder.
    :param episodes: how many episodes.
    :param workers: worker processes.
    :param fidelity: the env's fidelity level.
    :param progress: show a progress bar.
    :returns: the dataset's manifest entry (:func:`manifest_entry`).
    """
    t = time.perf_counter()
    eps = generate(task, make_policy, episodes, workers, fidelity, progress=progress)
    seconds = time.perf_counter() - t
    write_dataset(eps, task, behaviour, root, fidelity)
    return manifest_entry(task, behaviour, root, eps, seconds, workers, fidelity)


def transitions(dataset, grid):
    """A dataset as flat arrays of transitions: obs, action index (the grid's), doses, reward, next_obs,
    done (termination or truncation: the tasks' horizon is part of the task, and ``time_fraction`` is
    observed), behaviour_prob; and per-transition ``episode`` and ``t``.

    :param dataset: a Minari dataset of this package.
    :param grid: the :class:`~tissue_env.offline.DoseGrid` of its task.
    :returns: the dict of arrays.
    """
    obs, nobs, idx, dose, rew, done, prob, ep, tt = [], [], [], [], [], [], [], [], []
    for j, e in enumerate(dataset.iterate_episodes()):
        o = np.asarray(e.observations, np.float32)
        n = len(e.rewards)
        obs.append(o[:-1])
        nobs.append(o[1:])
        d = grid.codec.doses_batch(np.asarray(e.actions, np.float32).reshape(n, -1))
        dose.append(d)
        ai = np.asarray(e.infos["action_index"])[1:]
        idx.append(np.where(ai >= 0, ai, grid.indices(d)))
        rew.append(np.asarray(e.rewards, np.float64))
        dn = np.asarray(e.terminations, bool) | np.asarray(e.truncations, bool)
        done.append(dn)
        prob.append(np.asarray(e.infos["behaviour_prob"], np.float64)[1:])
        ep.append(np.full(n, j))
        tt.append(np.arange(n))
    cat = np.concatenate
    return {"obs": cat(obs), "next_obs": cat(nobs), "action": cat(idx).astype(np.int64), "doses": cat(dose),
            "reward": cat(rew), "done": cat(done), "behaviour_prob": cat(prob), "episode": cat(ep),
            "t": cat(tt)}


def write_manifest(entries, path):
    """Add ``entries`` to the manifest at ``path`` (written atomically: a kill leaves the old one or the new).

    :param entries: manifest entries (:func:`manifest_entry`).
    :param path: the manifest's path.
    """
    from .._files import write_text

    path = Path(path)
    old = json.loads(path.read_text()) if path.exists() else {}
    old.setdefault("schema", "tissue_env.offline_manifest/1")
    ds = old.setdefault("datasets", {})
    for e in entries:
        ds[e["dataset_id"]] = e
    write_text(path, json.dumps(old, indent=1, sort_keys=True) + "\n")
