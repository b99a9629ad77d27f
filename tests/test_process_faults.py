"""Process faults with real signals: sweep workers die with their driver, Ctrl-C keeps finished runs,
corrupt or foreign result files are recomputed, a stopped vector-env worker times out and is killed."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tissue_env.sweep import ResultFileWarning, Run, load_results, run_sweep

HERE = Path(__file__).resolve().parent
# the tests' helpers, and this tree's package (not another checkout's installed one: a worktree's children)
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), str(HERE.parent)]
                                                  + os.environ.get("PYTHONPATH", "").split(os.pathsep)))

DRIVER = r"""
import signal
signal.signal(signal.SIGINT, signal.default_int_handler)  # a shell's background job starts with SIGINT ignored
import sys
from tissue_env.sweep import Run, run_sweep
from _fault_fns import sleepy
out, mark = sys.argv[1], sys.argv[2]
runs = [Run(f"quick{i}", {"t": 0.05}, seed=i) for i in range(3)]
runs += [Run(f"slow{i}", {"t": 120, "mark": mark}, seed=10 + i) for i in range(2)]
run_sweep(runs, sleepy, out, workers=2, progress=False)
print("finished")
"""


def _gone(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False


def _children(pid):
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _wait(cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def _start_driver(tmp_path):
    out, mark = tmp_path / "out", tmp_path / "mark"
    p = subprocess.Popen([sys.executable, "-c", DRIVER, str(out), str(mark)], env=ENV, cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    marks = lambda: sorted(tmp_path.glob("mark.*"))  # noqa: E731
    assert _wait(lambda: len(marks()) == 2, 60), p.communicate(timeout=5) if p.poll() is not None else "no workers"
    return p, out, [int(m.suffix[1:]) for m in marks()]


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the pool's processes")
def test_sigkill_of_the_sweep_driver_takes_its_workers_with_it(tmp_path):
    p, out, workers = _start_driver(tmp_path)
    kids = _children(p.pid)  # the pool workers and multiprocessing's resource tracker
    assert set(workers) <= set(kids)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(10)
    try:
        assert _wait(lambda: all(_gone(k) for k in kids), 10), [k for k in kids if not _gone(k)]
    finally:
        for k in kids:
            if not _gone(k):
                os.kill(k, signal.SIGKILL)


def test_ctrl_c_writes_the_finished_runs_and_stops_the_workers(tmp_path):
    p, out, workers = _start_driver(tmp_path)
    assert _wait(lambda: len(list(out.glob("quick*.json"))) == 3, 30)
    os.killpg(p.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole process group
    try:
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode != 0 and "KeyboardInterrupt" in err
    assert sorted(x.name for x in out.iterdir()) == [f"quick{i}.json" for i in range(3)]  # no temporary left
    assert all(json.loads((out / f"quick{i}.json").read_text())["ok"] for i in range(3))
    assert _wait(lambda: all(_gone(w) for w in workers), 10)


def _count(cfg, seed):
    _count.calls.append(seed)
    return {"y": seed}


_count.calls = []


def test_corrupt_or_foreign_result_files_are_set_aside_and_recomputed(tmp_path):
    runs = [Run(f"r{i}", {}, seed=i) for i in range(4)]
    run_sweep(runs[3:], _count, tmp_path, workers=1, progress=False)  # r3: a good result from before
    (tmp_path / "r0.json").write_text("{not json")
    (tmp_path / "r1.json").write_text("[]")                                   # crashed _done before any run
    (tmp_path / "r2.json").write_text(json.dumps({"ok": True, "key": "other", "result": 1}))  # foreign
    (tmp_path / "stray.json").write_text("garbage")                            # failed the sweep after the work
    _count.calls.clear()
    with pytest.warns(ResultFileWarning) as rec:
        out = run_sweep(runs, _count, tmp_path, workers=1, progress=False, retry_failed=False)
    assert sorted(_count.calls) == [0, 1, 2]  # recomputed (retry_failed=False does not count them as done)
    assert {k: v["result"]["y"] for k, v in out.items()} == {"r0": 0, "r1": 1, "r2": 2, "r3": 3}
    assert len(rec) == 3 and all("computed again" in str(w.message) for w in rec)
    assert sorted(x.name for x in tmp_path.glob("*.bad-*")) == ["r0.json.bad-0", "r1.json.bad-0", "r2.json.bad-0"]
    assert (tmp_path / "stray.json").read_text() == "garbage"  # not the sweep's file: left alone
    with pytest.warns(ResultFileWarning, match="stray.json .*skipped"):
        assert set(load_results(tmp_path)) == {"r0", "r1", "r2", "r3"}


# ---------------------------------------------------------------- vector env
SMALL = dict(n0=40, horizon=12, control_interval=0.5, warmup=0.5)


def test_stopped_vector_env_worker_times_out_and_close_kills_it():
    from tissue_env.envs.vector_env import TherapyVectorEnv

    venv = TherapyVectorEnv(2, workers=2, timeout=2.0, **SMALL)
    pid = venv.worker_pids[0]
    try:
        venv.reset(seed=0)
        os.kill(pid, signal.SIGSTOP)
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match=rf"lane 1 \(worker pid {pid}.*did not answer 'step' within the "
                                               rf"timeout of 2 s \(the worker is stopped"):
            venv.step(np.zeros((2,) + venv.single_action_space.shape))
        assert time.monotonic() - t0 < 5
        with pytest.raises(RuntimeError, match="unusable"):
            venv.reset(seed=1)
        t0 = time.monotonic()
        venv.close()
        assert time.monotonic() - t0 < 5
        assert _wait(lambda: _gone(pid), 5)
    finally:
        if not _gone(pid):
            os.kill(pid, signal.SIGKILL)
    with pytest.raises(ValueError, match="timeout"):
        TherapyVectorEnv(2, workers=2, timeout=0, **SMALL)


EXIT_CHILD = r"""
import os, signal, sys
from tissue_env.envs.vector_env import TherapyVectorEnv
venv = TherapyVectorEnv(2, workers=2, n0=40, horizon=12, control_interval=0.5, warmup=0.5)
venv.reset(seed=0)
print(venv.worker_pids[0], flush=True)
os.kill(venv.worker_pids[0], signal.SIGSTOP)
sys.exit(0)  # never closed: the interpreter's exit must end the stopped worker
"""


def test_interpreter_exit_with_a_stopped_worker_does_not_hang():
    p = subprocess.Popen([sys.executable, "-c", EXIT_CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        out, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        pytest.fail(f"the interpreter's exit hung on a stopped worker: {err[-2000:]}")
    assert p.returncode == 0, err[-2000:]
    pid = int(out.split()[0])
    assert _wait(lambda: _gone(pid), 5)


# ---------------------------------------------------------------- evaluate()
EVAL = dict(n0=40, horizon=3, control_interval=0.2, warmup=0.2)   # episodes of a few ms
TASK = "tissue_env/Therapy-v0"
FAULTS = {"sigkill": r"the worker was killed by SIGKILL \(as the OOM killer does\)", "exit": "SystemExit: 3",
          "os_exit": "the worker exited with status 7", "keyboard": "KeyboardInterrupt",
          "error": "ValueError: the agent failed"}


def _faulty_at(monkeypatch, bad_seed, how):
    """The agent of seed ``bad_seed``'s episode fails as ``how`` says (forked workers inherit the patch)."""
    from _fault_fns import Faulty

    from tissue_env import evaluation as bench

    real = bench.run_episode

    def run(env, agent, seed):
        return real(env, Faulty(agent, how) if seed == bad_seed else agent, seed)

    monkeypatch.setattr(bench, "run_episode", run)


def _clean(seeds):
    from agents import NoTherapy
    from tissue_env import evaluation as bench

    return bench.evaluate(lambda c: NoTherapy(c), TASK, seeds, overrides=EVAL)


def test_a_forked_evaluation_gives_the_serial_episodes_in_seed_order():
    from agents import NoTherapy
    from tissue_env import evaluation as bench

    seeds = [7, 3, 3, 9, 1, 4, 2]   # a repeated seed: two records
    assert bench.evaluate(lambda c: NoTherapy(c), TASK, seeds, overrides=EVAL, workers=2, chunk=2) == _clean(seeds)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the workers")
@pytest.mark.parametrize("how", list(FAULTS))
def test_a_worker_fault_names_the_seed_within_seconds_keeps_the_finished_episodes_and_leaves_no_worker(
        monkeypatch, how):
    from agents import NoTherapy
    from tissue_env import evaluation as bench

    seeds = list(range(10))
    clean = _clean(seeds)
    _faulty_at(monkeypatch, 6, how)
    before = set(_children(os.getpid()))
    t0 = time.monotonic()
    with pytest.raises(bench.EvaluationError, match=rf"the episode of seed 6 failed in worker pid \d+: {FAULTS[how]}; "
                                                    rf"\d+ of 10 episodes finished") as ei:
        bench.evaluate(lambda c: NoTherapy(c), TASK, seeds, overrides=EVAL, workers=2, chunk=2)
    assert time.monotonic() - t0 < 20   # Pool.map waited forever on a dead worker
    e = ei.value
    got = [r["seed"] for r in e.records]
    assert e.seed == 6 and 6 in e.pending and not set(got) & set(e.pending) and set(got) | set(e.pending) == set(seeds)
    # seed 6's chunk [6, 7] is handed out only when a worker reports its second chunk done: two of the chunks
    # [0, 1], [2, 3], [4, 5] are complete whichever worker was slower (the other may be cut off mid-chunk)
    assert sum({a, a + 1} <= set(got) for a in (0, 2, 4)) >= 2, got
    assert got == sorted(got) and e.records == [clean[s] for s in got]   # the very episodes of a clean run
    assert _wait(lambda: set(_children(os.getpid())) <= before, 5), set(_children(os.getpid())) - before
    monkeypatch.undo()
    assert sorted(e.records + _clean(e.pending), key=lambda r: r["seed"]) == clean   # resumed: complete


def test_a_serial_fault_keeps_the_finished_episodes(monkeypatch):
    from agents import NoTherapy
    from tissue_env import evaluation as bench

    seeds = [5, 3, 8, 1]
    clean = _clean(seeds)
    _faulty_at(monkeypatch, 8, "error")
    with pytest.raises(bench.EvaluationError, match=r"the episode of seed 8 failed: ValueError: the agent failed; "
                                                    r"2 of 4 episodes finished") as ei:
        bench.evaluate(lambda c: NoTherapy(c), TASK, seeds, overrides=EVAL)
    assert ei.value.records == clean[:2] and ei.value.pending == [8, 1] and ei.value.seed == 8
    assert isinstance(ei.value.__cause__, ValueError)
    monkeypatch.undo()
    _faulty_at(monkeypatch, 8, "keyboard")   # the caller's own Ctrl-C: KeyboardInterrupt as it is, records kept
    with pytest.raises(KeyboardInterrupt) as ki:
        bench.evaluate(lambda c: NoTherapy(c), TASK, seeds, overrides=EVAL)
    assert ki.value.records == clean[:2] and ki.value.pending == [8, 1]


def test_a_vector_evaluation_fault_keeps_the_finished_episodes():
    from _fault_fns import FailsOnCall

    from tissue_env import evaluation as bench

    seeds = list(range(6))
    clean = _clean(seeds)
    # 2 envs, 3 steps an episode: calls 1-3 run seeds 0 and 1 to their end, 4 starts 2 and 3, 5 fails
    with pytest.raises(bench.EvaluationError, match=r"a batched step failed with the episodes of seeds \[2, 3\] in "
                                                    r"flight: ValueError: the agent failed on call 5; 2 of 6") as ei:
        bench.evaluate(FailsOnCall(5), TASK, seeds, overrides=EVAL, n_envs=2, workers=1)
    e = ei.value
    assert e.records == clean[:2] and e.pending == [2, 3, 4, 5] and e.seeds == [2, 3] and e.seed is None


EVAL_DRIVER = r"""
import os, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path.insert(0, os.environ["TESTS"])
from _fault_fns import Faulty
from agents import NoTherapy
from tissue_env import evaluation as bench
bench.run_episode = (lambda real: lambda env, agent, seed: real(env, Faulty(agent, "slow"), seed))(bench.run_episode)
bench.evaluate(lambda c: NoTherapy(c), "tissue_env/Therapy-v0", [1, 2, 3, 4], overrides=dict(n0=40, horizon=3,
               control_interval=0.2, warmup=0.2), workers=2, chunk=1)
"""


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the workers")
def test_sigkill_of_the_evaluating_process_takes_its_workers_with_it(tmp_path):
    env = dict(ENV, TISSUE_MARK=str(tmp_path / "mark"), TESTS=str(HERE))
    p = subprocess.Popen([sys.executable, "-c", EVAL_DRIVER], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    marks = lambda: sorted(tmp_path.glob("mark.*"))  # noqa: E731
    try:
        assert _wait(lambda: len(marks()) == 2, 90), p.communicate(timeout=5) if p.poll() is not None else "none"
        workers = [int(m.suffix[1:]) for m in marks()]
        assert set(workers) <= set(_children(p.pid))
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        assert _wait(lambda: all(_gone(w) for w in workers), 5), [w for w in workers if not _gone(w)]
    finally:
        if p.poll() is None:
            p.kill()
        for m in marks():
            if not _gone(int(m.suffix[1:])):
                os.kill(int(m.suffix[1:]), signal.SIGKILL)
