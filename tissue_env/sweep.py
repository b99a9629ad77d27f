"""Run a study as a list of independent runs, resumably.

A study is a list of :class:`Run` (a unique key, a JSON-able config and a
seed) and a top-level function ``fn(config, seed) -> dict`` (JSON-able).
:func:`run_sweep` writes each result to ``<out_dir>/<key>.json`` as soon as
it finishes (written to a temporary name, then renamed: a file is either
complete or absent), skips keys whose file already exists, and records a run
that raises as ``{"error": ...}`` without stopping the others.  An
interrupted sweep therefore resumes by calling it again.

Backend ``"local"``: a process pool on this machine (``workers`` processes,
default: the CPU count), with a progress bar.  Results do not depend on the
backend or on the number of workers: each run is seeded by its own seed.
"""
from __future__ import annotations

import json
import math
import os
import re
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
import multiprocessing as mp

_KEY = re.compile(r"^[A-Za-z0-9_.=+-]+$")


@dataclass(frozen=True)
class Run:
    key: str
    config: dict = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self):
        if not _KEY.match(self.key):
            raise ValueError(f"key = {self.key!r} is invalid; allowed: letters, digits and _ . = + -")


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


def _call(fn, run: Run, out_dir: str):
    path = Path(out_dir) / f"{run.key}.json"
    try:
        result = {"ok": True, "key": run.key, "seed": run.seed, "config": run.config, "result": fn(run.config, run.seed)}
    except Exception as e:  # a failing run is a result, not the end of the sweep
        result = {"ok": False, "key": run.key, "seed": run.seed, "config": run.config,
                  "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    _write_atomic(path, result)
    return run.key, result


def load_results(out_dir) -> dict:
    """All finished results in ``out_dir`` by key."""
    out = {}
    for p in sorted(Path(out_dir).glob("*.json")):
        out[p.stem] = json.loads(p.read_text())
    return out


def _done(path: Path, retry_failed: bool) -> bool:
    if not path.exists():
        return False
    if not retry_failed:
        return True
    try:
        return bool(json.loads(path.read_text()).get("ok"))
    except (OSError, ValueError):
        return False


def run_sweep(runs, fn, out_dir, backend="local", workers=None, progress=True, desc="runs",
              retry_failed=True) -> dict:
    """Run what is not yet done (and, with ``retry_failed``, what failed
    before); return every result (old and new) by key."""
    runs = list(runs)
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"runs: duplicate keys {dup[:5]}; allowed: unique keys")
    if backend != "local":
        raise ValueError(f"backend = {backend!r} is invalid; allowed: ['local']")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = [r for r in runs if not _done(out / f"{r.key}.json", retry_failed)]
    if workers is None:
        workers = os.cpu_count() or 1
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers = {workers!r} is invalid; allowed: an integer >= 1")
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc=desc, unit="run")
    try:
        if workers == 1 or len(todo) <= 1:
            for r in todo:
                _call(fn, r, str(out))
                if bar:
                    bar.update()
        else:
            # spawn: workers import the package fresh (numba's threads are not fork-safe)
            with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(_call, fn, r, str(out)) for r in todo]
                for f in as_completed(futs):
                    f.result()
                    if bar:
                        bar.update()
    finally:
        if bar:
            bar.close()
    done = load_results(out)
    return {k: done[k] for k in keys if k in done}
