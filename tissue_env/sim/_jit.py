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

Progress: a process that has to compile (the cache has no entry for a kernel
it is about to run) prints one line to stderr before the first compilation,
``tissue_env: compiling the simulator's kernels for this scene (first run
only, ~N s; cached in DIR)``, then one line per kernel called from Python (its
name, a dot per kernel it calls that compiles, then the count and seconds).  A warm cache prints
nothing: the lines come from numba's compile events (``numba.core.event``,
"numba:compile"), which fire only when a kernel is really compiled, not when
it is loaded from the cache.  ``TISSUE_ENV_QUIET=1`` silences them.  What a
scene compiles: dynamics.py's module docstring.
"""
from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numba as nb

_HERE = Path(__file__).resolve().parent
# pure-Python modules: they hold no kernel and no kernel imports them
_PURE = frozenset({"__init__.py", "tissue.py", "scenes.py", "observables.py", "errors.py",
                   "savefile.py", "construct.py", "driver.py", "guard.py", "state.py", "upkeep.py",
                   "starts.py"})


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


def sim_stamp(here: Path = _HERE) -> str:
    """Hash of every simulator module's source (kernels and pure-Python drivers
    alike), 16 hex digits: the key for caches of simulated *results* (e.g. the
    mixture predictor's s(dose)), which any change to the simulator can alter."""
    h = hashlib.sha256()
    for f in sorted(here.glob("*.py")):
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


# every non-inlined kernel of this package: id(dispatcher) -> (dispatcher, "module.function")
KERNELS = {}
# rough compile time of one kernel (s): the default env's first reset and step compiled 36 kernels in ~35 s
# on a 2-core VM loaded by another job (results/cold_start.md)
SECONDS_PER_KERNEL = 1.0


def quiet() -> bool:
    return os.environ.get("TISSUE_ENV_QUIET", "") not in ("", "0")


def uncached_kernels(cache_dir=None) -> list:
    """Names of this package's serial kernels with no index file (``*.nbi``) in the cache directory: what a
    scene may still have to compile (the threaded ones, ``*_par``, left out: most scenes never compile them)."""
    d = CACHE_DIR if cache_dir is None else Path(cache_dir)
    have = set()
    if d is not None and d.is_dir():
        have = {f.name.rsplit("-", 1)[0] for f in d.rglob("*.nbi")}
    return sorted(name for _, name in KERNELS.values() if name not in have and not name.endswith("_par"))


class _CompileProgress:
    """numba "numba:compile" listener: the first-compile line and the progress lines (module docstring).
    numba compiles under one global lock, so the nesting depth is per process; the lock here only guards
    against a listener call from another thread between two of numba's."""

    def __init__(self):
        self.lock = threading.Lock()
        self.announced = False
        self.depth = 0
        self.t0 = 0.0
        self.count = 0

    def _write(self, text):
        try:
            sys.stderr.write(text)
            sys.stderr.flush()
        except (OSError, ValueError, AttributeError):  # no usable stderr (closed, None under pythonw)
            pass

    def on_start(self, name):
        with self.lock:
            if self.depth == 0:
                self.t0 = time.perf_counter()
                self.count = 0
                if not quiet():
                    if not self.announced:
                        self.announced = True
                        n = len(uncached_kernels())
                        where = f"cached in {CACHE_DIR}" if CACHE_DIR is not None else "not cached"
                        est = f"~{max(5, round(n * SECONDS_PER_KERNEL, -1 if n > 10 else 0)):.0f} s; " if n else ""
                        self._write(f"tissue_env: compiling the simulator's kernels for this scene (first run only, "
                                    f"{est}{where})\n")
                    self._write(f"tissue_env:   {name} ")
            self.depth += 1

    def on_end(self, name):
        with self.lock:
            self.depth = max(0, self.depth - 1)
            self.count += 1
            if quiet():
                return
            if self.depth > 0:
                self._write(".")
            else:
                k = self.count
                self._write(f" {k} kernel{'s' if k != 1 else ''} in {time.perf_counter() - self.t0:.1f} s\n")


PROGRESS = _CompileProgress()


def _install_listener():
    try:
        from numba.core import event
    except ImportError:  # no event API: compile silently
        return

    class Listener(event.Listener):
        def on_start(self, ev):
            k = KERNELS.get(id(ev.data.get("dispatcher")))
            if k is not None:
                PROGRESS.on_start(k[1])

        def on_end(self, ev):
            k = KERNELS.get(id(ev.data.get("dispatcher")))
            if k is not None:
                PROGRESS.on_end(k[1])

    event.register("numba:compile", Listener())


_install_listener()


def _register(dispatcher, fn, options):
    if options.get("inline", "never") != "always":  # inlined ones are never compiled on their own
        KERNELS[id(dispatcher)] = (dispatcher, f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__qualname__}")
    return dispatcher


def njit(**options):
    """``numba.njit(**options)`` caching in :data:`CACHE_DIR` (or not caching when there is none)."""
    options.pop("cache", None)

    def deco(fn):
        global CACHE_DIR
        if CACHE_DIR is not None:
            old = nb.config.CACHE_DIR
            nb.config.CACHE_DIR = str(CACHE_DIR)  # numba picks the cache locator at decoration time
            try:
                return _register(nb.njit(cache=True, **options)(fn), fn, options)
            except RuntimeError as exc:  # "cannot cache function ...: no locator available"
                CACHE_DIR = None
                _warn_no_cache(f"{exc}")
            finally:
                nb.config.CACHE_DIR = old
        return _register(nb.njit(cache=False, **options)(fn), fn, options)

    return deco
