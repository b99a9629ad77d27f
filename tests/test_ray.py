"""The Ray backend of the sweep runner and the RLlib training script."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tissue_env.sweep import Run, load_results, run_sweep

ROOT = Path(__file__).resolve().parents[1]
import ray  # noqa: E402  (part of the test extra)


def noisy_square(cfg, seed):
    import numpy as np

    if cfg.get("fail"):
        raise ValueError(f"x = {cfg['x']} fails on purpose")
    return {"y": float(np.random.default_rng(seed).normal() + cfg["x"] ** 2)}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_local_and_ray_backends_give_identical_tables(tmp_path, local_ray):
    runs = [Run(f"p{i}", {"x": i, "fail": i == 3}, seed=100 + i) for i in range(8)]
    a = run_sweep(runs, noisy_square, tmp_path / "local", workers=2, progress=False)
    b = run_sweep(runs, noisy_square, tmp_path / "ray", backend="ray", progress=False)
    assert {k: v.get("result") for k, v in a.items()} == {k: v.get("result") for k, v in b.items()}
    assert not b["p3"]["ok"] and "fails on purpose" in b["p3"]["error"]  # recorded; the others ran
    assert sum(v["ok"] for v in b.values()) == 7


SLOW_STUDY = """
import sys, time
from pathlib import Path
from tissue_env.sweep import Run, run_sweep
def slow(cfg, seed):
    Path(cfg["log"]).open("a").write(f"{seed}\\n")
    time.sleep(0.4)
    return {"seed": seed}
if __name__ == "__main__":
    out, log = sys.argv[1], sys.argv[2]
    run_sweep([Run(f"r{i}", {"log": log}, seed=i) for i in range(10)], slow, out, workers=1, progress=False)
"""


def test_a_killed_sweep_resumes_with_the_remaining_runs_only(tmp_path):
    script = tmp_path / "study.py"
    script.write_text(SLOW_STUDY)
    out, log = tmp_path / "out", tmp_path / "calls.log"
    p = subprocess.Popen([sys.executable, str(script), str(out), str(log)], cwd=ROOT)
    while len(list(out.glob("r*.json"))) < 3:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    done_before = set(load_results(out))
    assert 3 <= len(done_before) < 10
    assert not any(q.name.endswith(".tmp") and q.stat().st_size == 0 for q in out.iterdir())
    log.write_text("")
    subprocess.run([sys.executable, str(script), str(out), str(log)], cwd=ROOT, check=True)
    rerun = {int(x) for x in log.read_text().split()}
    assert rerun == {i for i in range(10)} - {int(k[1:]) for k in done_before}
    assert set(load_results(out)) == {f"r{i}" for i in range(10)}


@pytest.mark.slow
@pytest.mark.parametrize("multi", [False, True])
def test_rllib_ppo_trains_on_both_envs(tmp_path, multi):
    cmd = [sys.executable, "-m", "tissue_env.training.rllib", "--preset", "easy", "--iterations", "1",
           "--env-runners", "1", "--batch", "128", "--num-cpus", "2", "--out", str(tmp_path / "m")]
    if multi:
        cmd += ["--multiagent", "--tumour"]
    env = dict(os.environ, RAY_DEDUP_LOGS="0")
    subprocess.run(cmd, check=True, cwd=ROOT, env=env, capture_output=True, timeout=600)
    import json

    meta = json.loads((tmp_path / "m" / "progress.json").read_text())
    assert meta["progress"][0]["env_steps"] >= 128
    assert (tmp_path / "m" / "checkpoint").exists()
