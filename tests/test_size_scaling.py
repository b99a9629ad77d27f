"""The size-scaling study (issue 34, item 1) at tiny settings: it runs, writes its report, resumes from its run
files, and refuses bad arguments."""
from __future__ import annotations

import numpy as np
import pytest

from studies.paper import size_scaling as ss

TINY = ["--sizes", "32,48,64", "--fractions", "0.1,0.25", "--f-n0", "48", "--reps", "2", "--reps-big", "2",
        "--time", "6", "--workers", "1"]


def test_runs_writes_and_resumes(tmp_path):
    ss.main(TINY + ["--out", str(tmp_path), "--runs", str(tmp_path / "size_scaling_runs")])
    md = (tmp_path / "size_scaling.md").read_text()
    assert md.startswith("# ") and "Command: `python -m studies.paper.size_scaling --sizes 32,48,64" in md
    assert (tmp_path / "size_scaling.png").stat().st_size > 0
    runs = sorted((tmp_path / "size_scaling_runs").glob("*.json"))
    # 3 sizes x (droplet, scattered, stripe, neutral) + f0 = 0.25 at 48 cells, 2 replicates each
    assert len(runs) == (3 * 4 + 1) * 2
    assert all(p.name.startswith("solid_") and "_t6_dt0.01_r" in p.name for p in runs)
    before = {p.name: p.stat().st_mtime_ns for p in runs}
    gone = runs[0]
    gone.unlink()
    ss.main(TINY + ["--out", str(tmp_path), "--runs", str(tmp_path / "size_scaling_runs")])
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "size_scaling_runs").glob("*.json")}
    assert set(after) == set(before)
    changed = [k for k in after if after[k] != before[k]]
    assert changed == [gone.name]   # only the missing run was computed again


def test_shells_and_stripe():
    t = ss.build(dict(geometry="stripe", mutant="a0x0.9", n0=64, f0=0.25, time=5.0), seed=1)
    ct = t.cell_types
    assert ct.sum() == 16
    x = t.positions[:, 0]
    assert x[ct == 1].max() <= x[ct == 0].min()   # a band of the smallest x
    d = ss.shells(ct, t.neighbors())
    nb = t.neighbors()
    for i in range(t.n):
        assert (d[i] == 1) == bool(np.any(ct[nb[i]] != ct[i]))
    assert set(np.unique(d)) <= {1, 2, 3}


def test_power_fit_recovers_an_exponent():
    rng = np.random.default_rng(0)
    ns = np.repeat([64, 256, 1024, 4096], 6)
    ys = 0.2 * ns ** -0.5 * (1 + 0.05 * rng.standard_normal(len(ns)))
    al, hw, a = ss.power_fit(ns, ys)
    assert abs(al + 0.5) < hw and hw < 0.05 and abs(a - 0.2) < 0.05


@pytest.mark.parametrize("bad", [["--reps", "1"], ["--fractions", "1.5"], ["--sizes", "abc"], ["--sizes", "8"],
                                 ["--time", "2"], ["--workers", "0"], ["--fractions", "0.001", "--f-n0", "64"]])
def test_refuses_bad_arguments(bad, capsys):
    with pytest.raises(SystemExit) as e:
        ss.parse_args(bad)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "allowed" in err or "not a comma-separated" in err
