"""numba compilation for the simulator's kernels, and where their cache lives.

Every kernel module decorates with :func:`njit` (``numba.njit`` with
``cache=True`` when a writable cache directory exists).

Cache directory: ``<parent>/tissue_env-<stamp>``, where ``stamp`` is a hash of
the source of every kernel module of this package (every ``sim/*.py`` except the
pure-Python drivers in ``_PURE``).  numba invalidates a cached function when its
own file changes, not when a function it inlines from another file, or a
module-level constant it freezes (``params.COL``), changes; a stale entry can
then crash.  With the stamp in the directory name, any change to any kernel
source selects a fresh, empty directory, so compiled code is never older than
its source.  Nothing is ever deleted inside the package, and two processes that
compile at once only ever create the same directory (``exist_ok``) and write
numba's own files, which numba writes to a temporary name and renames.

``parent``: ``$NUMBA_CACHE_DIR`` when set (numba's own setting, respected as the
parent), else the package's ``sim/__pycache__`` when writable, else
``$XDG_CACHE_HOME/tissue_env`` (default ``~/.cache/tissue_env``).  When none is
writable (a read-only install without a writable home), kernels compile
without caching (each process compiles again, ~20 s) and one
:class:`NumbaCacheWarning` says so.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numba as nb

_HERE = Path(__file__).resolve().parent
# pure-Python modules: they hold no kernel and no kernel imports them
_PURE = frozenset({"__init__.py", "tissue.py", "scenes.py", "observables.py", "errors.py",
                   "savefile.py"})


class NumbaCacheWarning(RuntimeWarning):
    """No writable numba cache directory: kernels are compiled in every process."""


def kernel_sources(here: Path = _HERE) -> list:
    return sorted(p for p in here.glob("*.py") if p.name not in _PURE)


def source_stamp(here: Path = _HERE) -> str:
    """Hash of every kernel module's source (names and bytes), 16 hex digits."""
    h = hashlib.sha256()
    for f in kernel_sources(here):
        h.update(f.name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=d).close()
        return True
    except OSError:
        return False


def _choose_cache_dir():
    """(directory or None, reason when None)."""
    name = f"tissue_env-{source_stamp()}"
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        d = Path(env) / name
        if _writable(d):
            return d, ""
        return None, f"NUMBA_CACHE_DIR = {env!r}: {d} is not writable"
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    tried = []
    for parent in (_HERE / "__pycache__", Path(xdg) / "tissue_env"):
        d = parent / name
        if _writable(d):
            return d, ""
        tried.append(str(d))
    return None, f"none of {tried} is writable (set NUMBA_CACHE_DIR to a writable directory to cache)"


CACHE_DIR, _WHY = _choose_cache_dir()
_warned = False


def _warn_no_cache(why):
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(f"tissue_env: numba kernels are compiled without caching ({why}); every process compiles "
                      f"them again (~20 s)", NumbaCacheWarning, stacklevel=3)


if CACHE_DIR is None:
    _warn_no_cache(_WHY)


def njit(**options):
    """``numba.njit(**options)`` caching in :data:`CACHE_DIR` (or not caching when there is none)."""
    options.pop("cache", None)

    def deco(fn):
        global CACHE_DIR
        if CACHE_DIR is not None:
            old = nb.config.CACHE_DIR
            nb.config.CACHE_DIR = str(CACHE_DIR)  # numba picks the cache locator at decoration time
            try:
                return nb.njit(cache=True, **options)(fn)
            except RuntimeError as exc:  # "cannot cache function ...: no locator available"
                CACHE_DIR = None
                _warn_no_cache(f"{exc}")
            finally:
                nb.config.CACHE_DIR = old
        return nb.njit(cache=False, **options)(fn)

    return deco
