"""numba cache: import works with no writable cache, and compiled code is never older than its source."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import tissue_env

PKG = Path(tissue_env.__file__).resolve().parent

# import the package, compile and run one small kernel, report where it cached and what was warned
PROBE = r"""
import json, warnings, sys
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    import tissue_env.sim as sim
    from tissue_env.sim import _jit
    from tissue_env.sim.predicates import orient
    v = orient(0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
print(json.dumps({"file": sim.__file__, "dir": None if _jit.CACHE_DIR is None else str(_jit.CACHE_DIR),
                  "v": v, "warnings": [str(x.message) for x in w if x.category is _jit.NumbaCacheWarning]}))
"""


def _copy(tmp_path):
    root = tmp_path / "install"
    shutil.copytree(PKG, root / "tissue_env", ignore=shutil.ignore_patterns("__pycache__"))
    return root


def _probe(root, env_extra, cwd=None):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env.update(env_extra)
    env["PYTHONPATH"] = str(root)
    r = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=cwd or root, capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(out["file"]).resolve().parent == (root / "tissue_env" / "sim").resolve(), out
    assert out["v"] == 1.0
    return out


def _blocker(tmp_path):
    """A path no one can create a directory under, root included (its parent is a regular file)."""
    f = tmp_path / "not_a_dir"
    f.write_text("")
    return f / "cache"


def test_unwritable_numba_cache_dir_compiles_without_caching_and_warns_once(tmp_path):
    root = _copy(tmp_path)
    out = _probe(root, {"NUMBA_CACHE_DIR": str(_blocker(tmp_path))})
    assert out["dir"] is None
    assert len(out["warnings"]) == 1 and "without caching" in out["warnings"][0], out["warnings"]
    assert "NUMBA_CACHE_DIR" in out["warnings"][0]


def test_read_only_install_without_writable_home_imports_and_runs(tmp_path):
    root = _copy(tmp_path)
    (root / "tissue_env" / "sim" / "__pycache__").write_text("")  # unwritable for root too ...
    os.chmod(root / "tissue_env" / "sim", 0o555)  # ... and read-only for a normal user
    try:
        block = _blocker(tmp_path)
        out = _probe(root, {"XDG_CACHE_HOME": str(block), "HOME": str(block)})
    finally:
        os.chmod(root / "tissue_env" / "sim", 0o755)
    assert out["dir"] is None
    assert len(out["warnings"]) == 1, out["warnings"]


def test_cache_dir_follows_kernel_sources_and_respects_numba_cache_dir(tmp_path):
    root = _copy(tmp_path)
    cache = tmp_path / "nc"
    first = _probe(root, {"NUMBA_CACHE_DIR": str(cache)})
    assert first["warnings"] == []
    assert Path(first["dir"]).parent == cache and Path(first["dir"]).name.startswith("tissue_env-")
    assert any(Path(first["dir"]).rglob("*.nbi")), "nothing was cached"
    # a driver module is not a kernel source: same directory, cached code reused
    with open(root / "tissue_env" / "sim" / "tissue.py", "a") as fh:
        fh.write("\n# a comment\n")
    assert _probe(root, {"NUMBA_CACHE_DIR": str(cache)})["dir"] == first["dir"]
    # any kernel source, even one the probed kernel does not live in: a fresh directory, so no stale code
    with open(root / "tissue_env" / "sim" / "params.py", "a") as fh:
        fh.write("\n# a comment\n")
    second = _probe(root, {"NUMBA_CACHE_DIR": str(cache)})
    assert second["dir"] != first["dir"] and Path(second["dir"]).parent == cache
    # nothing inside the package was written or deleted
    assert not (root / "tissue_env" / "sim" / "__pycache__").exists() or not any(
        (root / "tissue_env" / "sim" / "__pycache__").glob("tissue_env-*"))


def test_two_processes_compiling_into_one_cache_at_once(tmp_path):
    root = _copy(tmp_path)
    cache = tmp_path / "nc"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(root))
    procs = [subprocess.Popen([sys.executable, "-c", PROBE], env=env, cwd=root, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=240) for p in procs]
    for p, (_o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-3000:]
    dirs = {json.loads(o.strip().splitlines()[-1])["dir"] for o, _ in outs}
    assert len(dirs) == 1
    assert _probe(root, {"NUMBA_CACHE_DIR": str(cache)})["dir"] in dirs
