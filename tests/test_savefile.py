"""Tissue.load validates every field of a save file before any kernel sees it."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tissue_env.sim import CellType, Tissue

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    t = Tissue.random(40, types=[CellType(), CellType(a0=0.9)], fractions=[0.5, 0.5], seed=1)
    t.step(100)
    p = tmp_path_factory.mktemp("save") / "t.npz"
    t.save(p)
    return t, p


def _write(src, dst, arrays=None, meta=None):
    with np.load(src) as z:
        d = {k: z[k].copy() for k in z.files}
    m = json.loads(str(d["meta"]))
    for k, f in (arrays or {}).items():
        f(d[k])
    m.update(meta or {})
    d["meta"] = np.array(json.dumps(m))
    np.savez(dst, **d)
    return dst


def _set(idx, v):
    def f(a):
        a[idx] = v
    return f


# the reproducers: each crashed the process or ran silently on garbage before
@pytest.mark.parametrize("arrays, meta, field", [
    ({"tri": _set((0, 0), 10 ** 6)}, None, "tri[0, 0] = 1000000"),
    ({"ctype": _set(0, 2 ** 30)}, None, "ctype[0] = 1073741824"),
    ({"ctype": _set(0, 5)}, None, "ctype[0] = 5"),
    ({"adj": _set((3, 1), 10 ** 8)}, None, "adj[3, 1] = 100000000"),
    ({"off": _set((3, 1, 0), 100)}, None, "off[3, 1, 0] = 100"),
    (None, {"mu": -1.0}, "mu = -1.0"),
    (None, {"step": -1}, "step = -1"),
    (None, {"version": 99}, "version = 99"),
    (None, {"box": "double"}, "Delaunay"),
])
def test_load_refuses_each_reproducer_naming_the_field(saved, tmp_path, arrays, meta, field):
    t, p = saved
    if meta == {"box": "double"}:
        meta = {"box": [2 * float(t.box[0]), 2 * float(t.box[1])]}
    bad = _write(p, tmp_path / "bad.npz", arrays, meta)
    with pytest.raises(ValueError, match="allowed") as e:
        Tissue.load(bad)
    assert field in str(e.value)


def test_load_refuses_foreign_files(tmp_path):
    (tmp_path / "a.npz").write_bytes(b"not a zip")
    np.save(tmp_path / "b.npy", np.zeros(3))
    np.savez(tmp_path / "c.npz", x=np.zeros(3))
    for name in ("a.npz", "b.npy", "c.npz"):
        with pytest.raises(ValueError, match="save file"):
            Tissue.load(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        Tissue.load(tmp_path / "missing.npz")


def test_valid_save_still_loads_bitwise(saved, tmp_path):
    t, p = saved
    b = Tissue.load(p)
    assert np.array_equal(b.positions, t.positions) and np.array_equal(b.areas(), t.areas())
    c = t.copy()
    c.step(20)
    b.step(20)
    assert np.array_equal(b.positions, c.positions)


def test_a_thousand_corrupted_files_never_crash_or_load_garbage(tmp_path):
    """1,200 random corruptions of valid saves (indices, dtypes, shapes, values, meta, bytes), loaded in a
    subprocess: no signal exit, every file refused with ValueError or loaded into a fully consistent state."""
    r = subprocess.run([sys.executable, str(HERE / "_savefile_corrupt.py"), "1200", "13", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"exit {r.returncode} (negative: killed by a signal)\n{r.stderr[-3000:]}"
    c = json.loads(r.stdout.strip().splitlines()[-1])
    assert c["files"] == 1200
    assert c["other_exception"] == 0 and c["silent_garbage"] == 0, c["bad"]
    assert c["refused"] > 900 and c["accepted_consistent"] > 20  # both outcomes exercised
