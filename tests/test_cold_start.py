"""Cold start: a scene compiles only the kernels it runs, and says so (once) when it has to compile.

Each check runs in a subprocess with its own empty NUMBA_CACHE_DIR and lists the cache's index files
(``<module>.<function>-<line>.py3x.nbi``): numba writes one per compiled kernel.
"""
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import tissue_env

ROOT = Path(tissue_env.__file__).resolve().parent.parent

SCENE = r"""
import sys
from tissue_env.sim import Growth, Tissue
t = Tissue.random(100, seed=0)
t.threads = int(sys.argv[1])
if sys.argv[2] == "growth":
    t.growth = Growth()
t.step(5, 0.01)
"""

# (importing the package already compiles the kernels its env presets' checks run)
ONE_KERNEL = r"""
from tissue_env.sim.predicates import incircle
assert incircle(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.3, 0.3) > 0
"""


def _run(code, cache, *args, **env_extra):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "TISSUE_ENV_QUIET")}
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT), **env_extra)
    r = subprocess.run([sys.executable, "-c", code, *args], env=env, cwd=ROOT, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stderr


def _compiled(cache):
    return {f.name.split("-")[0] for f in Path(cache).rglob("*.nbi")}


def _modules(names):
    return {n.split(".")[0] for n in names}


@pytest.mark.slow
def test_a_scene_compiles_only_the_kernels_it_runs(tmp_path):
    cache = tmp_path / "nc"
    err = _run(SCENE, cache, "1", "none")
    serial = _compiled(cache)
    assert "dynamics.run_steps" in serial
    assert not {n for n in serial if n.startswith(("parallel.", "growth.")) or n.endswith("_par")}, sorted(serial)
    assert err.count("tissue_env: compiling the simulator's kernels") == 1, err
    assert str(cache) in err.splitlines()[0], err

    assert _run(SCENE, cache, "1", "none") == ""  # warm: silent, nothing new
    assert _compiled(cache) == serial

    if numba.config.NUMBA_NUM_THREADS >= 2:
        _run(SCENE, cache, "2", "none")
        threaded = _compiled(cache) - serial
        assert "parallel" in _modules(threaded) and "growth" not in _modules(_compiled(cache)), sorted(threaded)

    before = _compiled(cache)
    _run(SCENE, cache, "1", "growth")
    grown = _compiled(cache) - before
    assert "growth" in _modules(grown), sorted(grown)
    assert not {n for n in grown if n.startswith("parallel.") or n.endswith("_par")}, sorted(grown)


def test_first_compile_prints_one_line_then_progress_and_a_warm_cache_nothing(tmp_path):
    cache = tmp_path / "nc"
    err = _run(ONE_KERNEL, cache)
    lines = err.splitlines()
    assert lines and lines[0].startswith("tissue_env: compiling the simulator's kernels for this scene"), err
    assert "first run only" in lines[0] and str(cache) in lines[0]
    assert sum("compiling the simulator's kernels" in x for x in lines) == 1
    # one line per kernel called from Python (the import itself compiles a few: the env presets' checks)
    assert len(lines) > 1 and all(x.startswith("tissue_env:   ") and x.endswith(" s") for x in lines[1:]), err
    assert _run(ONE_KERNEL, cache) == ""


def test_tissue_env_quiet_silences_the_compile_lines(tmp_path):
    assert _run(ONE_KERNEL, tmp_path / "nc", TISSUE_ENV_QUIET="1") == ""
