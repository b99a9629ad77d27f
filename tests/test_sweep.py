"""The study runner: results per run, resume, failures recorded."""
import json

import pytest

from tissue_env.sweep import Run, load_results, run_sweep

CALLS = []


def square(cfg, seed):
    if cfg.get("fail"):
        raise RuntimeError(f"run {seed} fails on purpose")
    return {"y": cfg["x"] ** 2 + seed}


def counting(cfg, seed):
    CALLS.append(seed)
    return square(cfg, seed)


def test_runs_resume_and_failures_are_recorded(tmp_path):
    runs = [Run(f"r{i}", {"x": i, "fail": i == 2}, seed=i) for i in range(5)]
    out = run_sweep(runs, counting, tmp_path, workers=1, progress=False)
    assert [out[f"r{i}"]["ok"] for i in range(5)] == [True, True, False, True, True]
    assert out["r3"]["result"] == {"y": 12} and "fails on purpose" in out["r2"]["error"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"r{i}.json" for i in range(5)]  # no temporary left
    CALLS.clear()
    (tmp_path / "r4.json").unlink()  # as if killed before r4 finished
    out2 = run_sweep(runs, counting, tmp_path, workers=1, progress=False)
    assert sorted(CALLS) == [2, 4]  # only the missing and the failed run are recomputed
    assert out2["r4"] == out["r4"]
    CALLS.clear()
    run_sweep(runs, counting, tmp_path, workers=1, progress=False, retry_failed=False)
    assert CALLS == []


def test_a_result_computed_for_another_matched_input_is_computed_again(tmp_path):
    """``match``: a finished result whose config differs in a matched key (a retrained model's fingerprint) is
    set aside and recomputed; other config changes, and runs without the key, keep their results."""
    from tissue_env.sweep import ResultFileWarning

    runs = [Run("a", {"x": 1, "sha": "old"}, 0), Run("b", {"x": 2}, 0)]
    run_sweep(runs, counting, tmp_path, workers=1, progress=False, match=("sha",))
    CALLS.clear()
    run_sweep(runs, counting, tmp_path, workers=1, progress=False, match=("sha",))
    assert CALLS == []
    new = [Run("a", {"x": 3, "sha": "new"}, 0), Run("b", {"x": 2}, 0)]
    with pytest.warns(ResultFileWarning, match="another sha"):
        out = run_sweep(new, counting, tmp_path, workers=1, progress=False, match=("sha",))
    assert CALLS == [0] and out["a"]["result"] == {"y": 9} and out["a"]["config"]["sha"] == "new"
    assert (tmp_path / "a.json.bad-0").exists()
    CALLS.clear()
    run_sweep([Run("a", {"x": 4, "sha": "new"}, 0)], counting, tmp_path, workers=1, progress=False)
    assert CALLS == []   # without match the key alone decides, as before


def test_process_pool_gives_the_same_results(tmp_path):
    runs = [Run(f"k{i}", {"x": i}, seed=10 * i) for i in range(6)]
    a = run_sweep(runs, square, tmp_path / "a", workers=1, progress=False)
    b = run_sweep(runs, square, tmp_path / "b", workers=2, progress=False)
    assert {k: v["result"] for k, v in a.items()} == {k: v["result"] for k, v in b.items()}
    assert json.loads((tmp_path / "b" / "k5.json").read_text())["result"] == {"y": 75}
    assert set(load_results(tmp_path / "b")) == {f"k{i}" for i in range(6)}


def test_bad_runs_are_refused():
    with pytest.raises(ValueError, match="key"):
        Run("a/b")
    with pytest.raises(ValueError, match="duplicate"):
        run_sweep([Run("a"), Run("a")], square, "/tmp/never")
    with pytest.raises(ValueError, match="backend"):
        run_sweep([Run("a", {"x": 1})], square, "/tmp/never", backend="slurm")


def test_ray_backend_without_ray_says_how_to_install(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ImportError, match=r"pip install 'tissue_env\[ray\]'"):
        run_sweep([Run("a", {"x": 1})], square, tmp_path, backend="ray", progress=False)
