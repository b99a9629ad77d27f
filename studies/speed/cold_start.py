"""Cold start: the first env reset and step of a process, with an empty and with a filled numba cache.

    python -m studies.speed.cold_start [--repeats 3] [--baseline-rev REV] [--fresh-venv]

Each measurement is a fresh interpreter (a subprocess) that imports gymnasium and tissue_env, makes
``tissue_env/Therapy-v0``, resets it (seed 0) and takes one step.  cold: with an empty NUMBA_CACHE_DIR (every
kernel the scene runs is compiled; the package's own cache under ``sim/__pycache__`` is not used since
NUMBA_CACHE_DIR takes precedence); warm: the same again with the cache the cold run filled.  Times: wall from
the subprocess's start (interpreter start included) to the end of the step, and the part after the imports
(the import itself compiles the kernels the env presets' checks run).  Also: the kernels the cold run cached
(index files) and the compile lines it printed.

``--baseline-rev REV``: also measure the package as of git revision REV (``git archive`` into a temporary
folder), interleaved with the checkout, repeat by repeat.  ``--fresh-venv``: also create a virtual
environment in a temporary folder, ``pip install`` the checkout into it (base dependencies only: no torch)
and time a cold run there (needs the package index; the install time is reported too).  Medians over
``--repeats``.  Writes results/cold_start.md.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli

SCRIPT = "-m studies.speed.cold_start"
ROOT = Path(__file__).resolve().parents[2]
WARM_LIMIT_S = 3.0

PROBE = r"""
import json, time
t0 = time.perf_counter()
import gymnasium as gym
import tissue_env
t1 = time.perf_counter()
e = gym.make("tissue_env/Therapy-v0")
e.reset(seed=0)
e.step(e.action_space.sample())
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "after_import_s": t2 - t1, "file": tissue_env.__file__}))
"""


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline-rev", default=None, help="also measure this git revision (e.g. a commit before)")
    ap.add_argument("--fresh-venv", action="store_true", help="also time a cold run in a fresh venv (pip install)")
    return cli.parse(ap, SCRIPT, argv)


def probe(python, cache, pythonpath=None, cwd=None):
    """One fresh process: {wall_s, import_s, after_import_s, kernels, compile_lines}."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH", "TISSUE_ENV_QUIET")}
    env["NUMBA_CACHE_DIR"] = str(cache)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    c = time.perf_counter()
    r = subprocess.run([str(python), "-c", PROBE], env=env, cwd=cwd or tempfile.gettempdir(), capture_output=True,
                       text=True, timeout=1800)
    wall = time.perf_counter() - c
    if r.returncode != 0:
        raise RuntimeError(f"probe failed ({python}): {r.stderr[-2000:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["wall_s"] = wall
    out["kernels"] = sum(1 for _ in Path(cache).rglob("*.nbi"))
    out["compile_lines"] = sum(1 for x in r.stderr.splitlines() if x.startswith("tissue_env:"))
    return out


def cold_and_warm(python, tmp, pythonpath=None, cwd=None):
    cache = Path(tempfile.mkdtemp(prefix="nc-", dir=tmp))
    cold = probe(python, cache, pythonpath, cwd)
    warm = probe(python, cache, pythonpath, cwd)
    return cold, warm


def export_rev(rev, dest):
    dest.mkdir(parents=True)
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "tissue_env"], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch.stdout, check=True)
    return dest


def fresh_venv(tmp):
    """(python of a new venv with the checkout pip-installed, install seconds)."""
    d = Path(tmp) / "venv"
    c = time.perf_counter()
    venv.create(d, with_pip=True)
    py = d / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(ROOT)], check=True, timeout=3600)
    return py, time.perf_counter() - c


def _med(runs, key):
    v = np.array([r[key] for r in runs])
    return f"{np.median(v):.1f}" + (f" ({v.min():.1f}-{v.max():.1f})" if len(v) > 1 else "")


def run_study(args):
    versions = [("this checkout", ROOT)]
    with tempfile.TemporaryDirectory(prefix="cold_start-") as tmp:
        tmp = Path(tmp)
        if args.baseline_rev:
            versions.append((f"revision {args.baseline_rev}", export_rev(args.baseline_rev, tmp / "baseline")))
        res = {name: ([], []) for name, _ in versions}
        for _ in report.progress(range(args.repeats), "repeats", unit="repeat"):
            for name, path in versions:
                cold, warm = cold_and_warm(sys.executable, tmp, pythonpath=path)
                assert Path(cold["file"]).resolve().is_relative_to(Path(path).resolve()), cold["file"]
                res[name][0].append(cold)
                res[name][1].append(warm)
                report.say(f"{name}: cold {cold['wall_s']:.1f} s, warm {warm['wall_s']:.1f} s")
        venv_rows = []
        if args.fresh_venv:
            py, inst = fresh_venv(tmp)
            cold, warm = cold_and_warm(py, tmp, cwd=tmp)
            venv_rows.append((inst, cold, warm))
    lines = report.header(
        "Cold start: the first env reset and step", args.command,
        "One fresh process each: import gymnasium and tissue_env, make tissue_env/Therapy-v0, reset(seed=0),",
        "step once.  cold: empty NUMBA_CACHE_DIR; warm: the same again with the cache the cold run filled.",
        f"Seconds, median (min-max) of {args.repeats}; 'total' is wall from the subprocess's start (interpreter",
        "start included), 'after import' from the end of the imports (the import already compiles the kernels",
        "the env presets' checks run).  kernels: index files the cold run cached; lines: compile lines it printed.")
    lines += ["| code | cold total | cold after import | cold import | warm total | warm after import | kernels | "
              "lines |", "|---|---|---|---|---|---|---|---|"]
    for name, _ in versions:
        cold, warm = res[name]
        lines.append(f"| {name} | {_med(cold, 'wall_s')} | {_med(cold, 'after_import_s')} | "
                     f"{_med(cold, 'import_s')} | {_med(warm, 'wall_s')} | {_med(warm, 'after_import_s')} | "
                     f"{cold[0]['kernels']} | {cold[0]['compile_lines']} |")
    for inst, cold, warm in venv_rows:
        lines.append(f"| fresh venv (pip install: {inst:.0f} s) | {cold['wall_s']:.1f} | "
                     f"{cold['after_import_s']:.1f} | {cold['import_s']:.1f} | {warm['wall_s']:.1f} | "
                     f"{warm['after_import_s']:.1f} | {cold['kernels']} | {cold['compile_lines']} |")
    warm = float(np.median([r["wall_s"] for r in res["this checkout"][1]]))
    lines += ["", f"Warm start of this checkout: {warm:.1f} s ({'within' if warm < WARM_LIMIT_S else 'ABOVE'} the "
              f"{WARM_LIMIT_S:g} s target)."]
    report.write(Path(args.out) / "cold_start.md", lines)
    return res


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
