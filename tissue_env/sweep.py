"""Run a study as a list of independent runs, resumably.

A study is a list of :class:`Run` (a unique key, a JSON-able config and a
seed) and a top-level function ``fn(config, seed) -> dict`` (JSON-able).
:func:`run_sweep` writes each result to ``<out_dir>/<key>.json`` as soon as
it finishes (written to a temporary name, then renamed: a file is either
complete or absent), skips keys whose file already exists, and records a run
that raises as ``{"error": ...}`` without stopping the others.  An
interrupted sweep therefore resumes by calling it again.

Backend ``"local"``: a process pool on this machine (``workers`` processes,
default: the CPU count), with a progress bar.  Backend ``"ray"``: Ray tasks,
on a local Ray or a cluster (``address``); Ray is an optional extra.  Results
do not depend on the backend or on the number of workers: each run is seeded
by its own seed.  Only the calling process writes result files.

Faults: pool workers die with their driver (each watches its parent and
exits within ~0.5 s of it vanishing, e.g. a SIGKILL); workers ignore SIGINT,
and a Ctrl-C of the driver writes every run that has finished before it
stops the pool and re-raises.  A run's result file that is not valid JSON,
not a result object, or names another key (corrupt or foreign) is set aside
as ``<key>.json.bad-<n>`` with a :class:`ResultFileWarning` and the run is
computed again (also with ``retry_failed=False``); other ``.json`` files in
the directory are not the sweep's business, and :func:`load_results` skips
the ones that are not results, with the same warning.
"""
from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import re
import sys
import traceback
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from tissue_env._checks import invalid

_KEY = re.compile(r"^[A-Za-z0-9_.=+-]+$")


@dataclass(frozen=True)
class Run:
    """One point of a study.

    :param key: its unique name, the result file's stem (letters, digits and ``_ . = + -``).
    :param config: what ``fn`` gets as its config (JSON-able).
    :param seed: what ``fn`` gets as its seed.
    :raises ValueError: for a key with other characters.
    """

    key: str
    config: dict = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self):
        if not _KEY.match(self.key):
            raise invalid("key", self.key, "letters, digits and _ . = + -")


def _jsonable(x):
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    return x


def _write_atomic(path: Path, obj):
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(_jsonable(obj)))
    os.replace(tmp, path)


def _call(fn, run: Run):
    """Run one study point; never raises (a failure is recorded as a result).
    Returns JSON-able data: the driver, not the worker, writes the file, so a
    cluster needs no shared file system and two workers never write one file."""
    try:
        result = {"ok": True, "key": run.key, "seed": run.seed, "config": run.config,
                  "result": fn(run.config, run.seed)}
    except Exception as e:  # a failing run is a result, not the end of the sweep
        result = {"ok": False, "key": run.key, "seed": run.seed, "config": run.config,
                  "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    return run.key, _jsonable(result)


def _ray_map(fn, todo, finished, address, workers, cpus_per_run):
    try:
        import ray
    except ImportError:
        raise ImportError("backend 'ray' needs Ray: pip install 'tissue_env[ray]' "
                          "(or pip install 'ray[tune]')") from None
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    mod = sys.modules.get(getattr(fn, "__module__", ""), None)
    if mod is not None and mod.__name__ != "__main__" and mod.__name__.split(".")[0] not in ("tissue_env", "agents"):
        # a study script or test imported as a module is not importable on Ray's workers: ship it by value
        ray.cloudpickle.register_pickle_by_value(mod)
    task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(_call)
    pending = [task.remote(fn, r) for r in todo]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        finished(*ray.get(ready[0]))


class ResultFileWarning(RuntimeWarning):
    """A result file was corrupt or foreign: set aside and (in a sweep) computed again."""


def _set_aside(path: Path, why: str):
    for i in range(1000):
        dst = path.with_name(f"{path.name}.bad-{i}")
        if not dst.exists():
            break
    try:
        os.replace(path, dst)
        where = f"moved to {dst.name}"
    except OSError as e:
        where = f"could not be moved ({e})"
    warnings.warn(f"result file {path} is {why}: {where}; its run will be computed again", ResultFileWarning,
                  stacklevel=3)


def _read_result(path: Path, set_aside=True):
    """The result object in ``path``, or None when it is corrupt or foreign: then, with ``set_aside``, the file
    is moved to ``<name>.bad-<n>`` (its run is computed again), else it is skipped; a warning either way."""
    why = None
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        why = f"not valid JSON ({type(e).__name__}: {str(e)[:80]})"
    else:
        if not isinstance(obj, dict) or not isinstance(obj.get("ok"), bool) or obj.get("key") != path.stem:
            why = (f"not a result of run '{path.stem}' (a JSON {type(obj).__name__} without 'ok' and "
                   f"'key' = '{path.stem}')")
    if why is None:
        return obj
    if set_aside:
        _set_aside(path, why)
    else:
        warnings.warn(f"{path} is {why}: skipped", ResultFileWarning, stacklevel=3)
    return None


def load_results(out_dir) -> dict:
    """All finished results in ``out_dir`` by key; a file that is not one (corrupt, or a stray .json) is
    skipped with a :class:`ResultFileWarning`.

    :param out_dir: the sweep's folder.
    :returns: ``{key: result object}``.
    """
    out = {}
    for p in sorted(Path(out_dir).glob("*.json")):
        r = _read_result(p, set_aside=False)
        if r is not None:
            out[p.stem] = r
    return out


def _done(path: Path, retry_failed: bool, run=None, match=()) -> bool:
    if not path.exists():
        return False
    r = _read_result(path)
    if r is None:
        return False
    cfg = _jsonable(run.config) if run is not None else {}
    moved = [k for k in match if (r.get("config") or {}).get(k) != cfg.get(k)]
    if moved:   # computed for another input (e.g. a retrained model): not this run's result
        _set_aside(path, "computed for another " + ", ".join(
            f"{k} ({(r.get('config') or {}).get(k)!r}, now {cfg.get(k)!r})" for k in moved))
        return False
    return r["ok"] or not retry_failed


def _watch_parent(parent_pid):
    """Pool worker initializer (:func:`tissue_env._workers.die_with_parent`): ignore Ctrl-C (the driver
    handles it) and exit when the driver is gone."""
    from ._workers import die_with_parent

    die_with_parent(parent_pid)


BACKENDS = ("local", "ray")


def run_sweep(runs, fn, out_dir, backend="local", workers=None, progress=True, desc="runs",
              retry_failed=True, address=None, cpus_per_run=1, match=()) -> dict:
    """Run what is not yet done (and, with ``retry_failed``, what failed before); return every result (old and
    new) by key.

    :param runs: the study's :class:`Run` s (unique keys).
    :param fn: a top-level function ``fn(config, seed) -> dict`` (JSON-able), importable by the workers.
    :param out_dir: the folder of the result files ``<key>.json`` (made if absent).
    :param backend: ``"local"`` (a process pool here) or ``"ray"`` (Ray tasks; the ``ray`` extra).
    :param workers: the local pool's processes, or a local Ray's CPUs (None: the CPU count).
    :param progress: show a progress bar (tqdm) while runs are left.
    :param desc: the progress bar's label.
    :param retry_failed: run again the runs whose stored result is a failure.
    :param address: the Ray cluster (``ray.init(address=...)``); None starts a local Ray with ``workers`` CPUs,
        or joins the one already initialised.
    :param cpus_per_run: the CPUs each Ray task reserves.
    :param match: config keys whose stored value must equal the run's for a finished result to count (e.g. a
        fingerprint of the model it evaluated); a result computed for another value is set aside as
        ``<key>.json.bad-<n>`` with a :class:`ResultFileWarning` and computed again.
    :returns: ``{key: result object}`` for every run of ``runs`` that has a result file.
    :raises ValueError: for duplicate keys, an unknown backend or a bad ``workers``.
    :raises ImportError: for ``backend="ray"`` without Ray.
    """
    runs = list(runs)
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"runs: duplicate keys {dup[:5]}; allowed: unique keys")
    if backend not in BACKENDS:
        raise invalid("backend", backend, f"{list(BACKENDS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = [r for r in runs if not _done(out / f"{r.key}.json", retry_failed, r, match)]
    if workers is None:
        workers = os.cpu_count() or 1
    if not (isinstance(workers, int) and workers >= 1):
        raise invalid("workers", workers, "an integer >= 1")
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc=desc, unit="run")

    def finished(key, result):
        _write_atomic(out / f"{key}.json", result)
        if bar:
            bar.update()

    try:
        if backend == "ray":
            _ray_map(fn, todo, finished, address, workers, cpus_per_run)
        elif workers == 1 or len(todo) <= 1:
            for r in todo:
                finished(*_call(fn, r))
        else:
            _pool_map(fn, todo, finished, workers)
    finally:
        if bar:
            bar.close()
    return _collect(out, keys)


def _pool_map(fn, todo, finished, workers):
    """Run ``todo`` on a local process pool, handing each result to ``finished`` as it comes; on Ctrl-C (or a
    broken pool) every run that has finished is handed on before the pool is stopped and the error re-raised."""
    # spawn: workers import the package fresh (numba's threads are not fork-safe)
    ex = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                             initializer=_watch_parent, initargs=(os.getpid(),))
    futs = []
    written = set()
    try:
        futs = [ex.submit(_call, fn, r) for r in todo]
        for f in as_completed(futs):
            finished(*f.result())
            written.add(f)
    except BaseException:  # Ctrl-C (or a broken pool): keep every run that has finished, stop the rest
        for f in futs:
            if f not in written and f.done() and not f.cancelled() and f.exception() is None:
                finished(*f.result())
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.kill()
        for p in procs:
            p.join(5)
        raise
    ex.shutdown(wait=True)


def _collect(out, keys):
    """The results of this sweep's own runs in ``out`` by key (a stray .json in out_dir is not its business)."""
    done = {}
    for k in keys:
        p = out / f"{k}.json"
        r = _read_result(p) if p.exists() else None
        if r is not None:
            done[k] = r
    return done


def add_arguments(ap):
    """--backend / --address / --cpus-per-run for a study script's argparse parser.

    :param ap: the ``argparse.ArgumentParser``.
    :returns: the same parser.
    """
    ap.add_argument("--backend", choices=BACKENDS, default="local",
                    help="local: a process pool here; ray: Ray tasks (pip install 'tissue_env[ray]')")
    ap.add_argument("--address", default=None, help="Ray cluster address (ray backend; default: a local Ray)")
    ap.add_argument("--cpus-per-run", type=int, default=1, help="CPUs reserved per run (ray backend)")
    return ap


def backend_kwargs(args) -> dict:
    """The sweep options of parsed arguments (:func:`add_arguments`), as :func:`run_sweep` takes them.

    :param args: the parsed arguments.
    :returns: ``{"backend", "address", "cpus_per_run"}``.
    """
    return {"backend": args.backend, "address": args.address, "cpus_per_run": args.cpus_per_run}


def write_csv(rows, path, columns=None):
    """A study's table: one line per dict in ``rows`` (floats to 5 significant digits).

    :param rows: dicts, one per line.
    :param path: the CSV file to write.
    :param columns: the columns, in order (None: the first row's keys).
    """
    rows = list(rows)
    cols = list(columns or (rows[0] if rows else []))
    with open(path, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(f"{r[c]:.5g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n")
