"""SPV simulator: numpy + numba, no RL, plotting or file formats beyond save/load."""


def _numba_cache_guard():
    """Drop this package's numba cache when any kernel source changed.

    numba invalidates a cached function when its own file changes, not when
    a function it inlines or calls from another file does; a stale entry can
    then crash.  A stamp of all kernel sources makes every change invalidate
    the whole package's cache (a recompile, ~20 s, instead of a segfault).
    """
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(here.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    stamp = h.hexdigest()
    cache = here / "__pycache__"
    mark = cache / "kernels.stamp"
    try:
        if mark.exists() and mark.read_text() == stamp:
            return
        if cache.is_dir():
            for p in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
                p.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        mark.write_text(stamp)
    except OSError:  # read-only install: numba falls back to its own cache dir
        pass


_numba_cache_guard()

from .errors import SimulationError  # noqa: E402
from .growth import Growth  # noqa: E402
from .params import FIELDS, CellType  # noqa: E402
from .tissue import MIN_CELLS, GuardWarning, RateWarning, Tissue  # noqa: E402

__all__ = ["CellType", "Tissue", "Growth", "SimulationError", "FIELDS", "MIN_CELLS", "RateWarning", "GuardWarning"]
