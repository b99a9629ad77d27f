"""The therapy environments against the official checkers, and what a user
of env.step relies on: spaces, seeding, bad input, failure handling."""
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

import tissue_env  # noqa: F401  (registers the ids)
from tissue_env.envs import ENV_IDS, Shift, Therapy, preset
from tissue_env.envs.parallel_env import TherapyParallelEnv
from tissue_env.envs.therapy_env import TherapyEnv
from tissue_env.sim import SimulationError

SMALL = dict(n0=40, horizon=12, control_interval=0.5, warmup=0.5)


@pytest.mark.parametrize("mode", ["box", "symmetric", "discrete"])
@pytest.mark.parametrize("obs", ["vector", "image", "dict"])
def test_gymnasium_checker(mode, obs):
    env = gym.make("tissue_env/Therapy-v0", action=mode, observation=obs, **SMALL).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env, skip_render_check=False)


@pytest.mark.parametrize("obs", ["vector", "image", "dict"])
def test_sb3_checker_without_warnings(obs):
    from stable_baselines3.common.env_checker import check_env

    env = TherapyEnv(preset("symmetric", observation=obs, **SMALL))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def test_registered_ids_make_and_vectorise():
    for env_id in ENV_IDS:
        env = gym.make(env_id, **SMALL)
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        env.close()
    env = gym.make("tissue_env:tissue_env/Therapy-v0")
    assert env.spec.max_episode_steps is None  # no TimeLimit: each env ends at its own horizon (test_edges.py)
    for mode in ("sync", "async"):
        venv = gym.make_vec("tissue_env/Therapy-v0", num_envs=2, vectorization_mode=mode, **SMALL)
        obs, _ = venv.reset(seed=[5, 6])
        assert obs.shape == (2, venv.single_observation_space.shape[0])
        for _ in range(3):
            obs, r, term, trunc, info = venv.step(np.full((2, 2), 0.5, np.float32))
        assert np.all(np.isfinite(obs)) and r.shape == (2,)
        assert not np.array_equal(obs[0], obs[1])  # different seeds, different tissues
        venv.close()


def rollout(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info["n"], info["f"], info["flips"], info["births"]))
        if term or trunc:
            break
    return out


def test_multistep_determinism_gym():
    rng = np.random.default_rng(0)
    acts = rng.uniform(0, 1, (12, 2)).astype(np.float32)
    a = rollout(TherapyEnv(preset(**SMALL)), acts, seed=11)
    b = rollout(TherapyEnv(preset(**SMALL)), acts, seed=11)
    c = rollout(TherapyEnv(preset(**SMALL)), acts, seed=12)
    assert len(a) == len(b) > 5
    for x, y in zip(a, b):
        for u, v in zip(x if isinstance(x, tuple) else (x,), y if isinstance(y, tuple) else (y,)):
            assert np.array_equal(u, v)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_observations_are_fresh_and_documented():
    env = TherapyEnv(preset(**SMALL))
    o1, i1 = env.reset(seed=0)
    o1_copy = o1.copy()
    o2, *_ = env.step(np.array([1.0, 0.0], np.float32))
    assert o1 is not o2 and np.array_equal(o1, o1_copy)
    ix = {name: i for i, name in enumerate(env.observation_names)}
    assert len(ix) == env.observation_space.shape[0]
    assert o2[ix["dose_raise_a0"]] == 1.0 and o2[ix["dose_lower_p0"]] == 0.0
    assert o2[ix["time_fraction"]] == pytest.approx(1 / SMALL["horizon"])
    assert o2[ix["f"]] == pytest.approx(env.core.tissue.cell_types.mean())
    assert o2[ix["n_over_n0"]] == pytest.approx(env.core.tissue.n / SMALL["n0"])
    t = env.core.tissue
    mut = t.cell_types == 1
    assert o2[ix["area_m"]] == pytest.approx(t.areas()[mut].mean(), rel=1e-6)
    assert o2[ix["pressure_r"]] == pytest.approx(t.pressures()[~mut].mean(), rel=1e-5)


def test_discrete_action_maps_to_dose_grid():
    env = TherapyEnv(preset("discrete", dose_levels=3, **SMALL))
    assert env.action_space.n == 9
    assert env.doses_from_action(0).tolist() == [0, 0]
    assert env.doses_from_action(5).tolist() == [1.0, 0.5]  # 5 = 2 + 1 * 3
    with pytest.raises(ValueError, match="action"):
        env.doses_from_action(9)


def test_therapy_changes_the_mutant_only_as_configured():
    cfg = preset(**SMALL, therapies=(Therapy("a", {"a0": 0.4}, selectivity=0.75),
                                     Therapy("g", (Shift("gamma", 1.0, mode="scale"),))))
    r, m = cfg.cell_types([1.0, 0.5])
    assert m.a0 == pytest.approx(0.8 + 0.4) and r.a0 == pytest.approx(1.0 + 0.1)
    assert m.gamma == pytest.approx(1.5) and r.gamma == pytest.approx(1.0)
    env = TherapyEnv(cfg)
    env.reset(seed=0)
    env.step(np.array([1.0, 0.5], np.float32))
    assert env.core.tissue.types[1].a0 == pytest.approx(1.2)


@pytest.mark.parametrize("bad, match", [
    (np.array([np.nan, 0.0]), r"action\[0\].*raise_a0.*nan"),
    (np.array([0.0, 1.5]), r"action\[1\].*lower_p0.*1.5.*\[0, 1\]"),
    (np.array([0.5]), r"shape"),
    (np.array([0.5 + 1j, 0.0]), r"complex"), ({"a": 1}, r"invalid"), (None, r"invalid"), ("3", r"invalid"),
    (2 ** 70, r"invalid"), ([True, False], r"bool"),
])
def test_bad_actions_raise_before_anything_changes(bad, match):
    env = TherapyEnv(preset(**SMALL))
    env.reset(seed=0)
    before = env.core.tissue.positions
    with pytest.raises(ValueError, match=match):
        env.step(bad)
    assert np.array_equal(before, env.core.tissue.positions) and env.core.t == 0
    env.step(np.array([1.0 + 5e-7, 0.0]))  # float32 rounding: clipped, documented


@pytest.mark.parametrize("kw, match", [
    ({"n0": 5}, "n0"), ({"f0": 1.5}, "f0"), ({"dt": -0.01}, "dt"), ({"horizon": 0}, "horizon"),
    ({"control_interval": 0.015}, "control_interval"), ({"observation": "pixels"}, "observation"),
    ({"therapies": (Therapy("x", {"a0": -0.9}),)}, "invalid cell type.*a0"),
    ({"tumour_shifts": {"colour": 0.1}}, "tumour_shifts"),
])
def test_bad_config_names_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        preset(**kw)


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match="Shift.param = 'stiffness'"):
        Therapy("t", {"stiffness": 1.0})
    with pytest.raises(ValueError, match="no field"):
        preset(n_cells=100)
    with pytest.raises(ValueError, match="no field"):
        gym.make("tissue_env/Therapy-v0", n_cells=100)


def test_numerical_failure_truncates_with_error(monkeypatch):
    env = TherapyEnv(preset(**SMALL))
    env.reset(seed=0)

    def boom(*a, **k):
        raise SimulationError("step 3 of this call: cell 7 moved too far", step=3, cell=7, kind="blowup")

    monkeypatch.setattr(env.core.tissue, "step", boom)
    obs, r, term, trunc, info = env.step(np.array([0.0, 0.0]))
    assert trunc and not term and info["reason"] == "error" and "cell 7" in info["error"]
    assert np.all(np.isfinite(obs))


def test_collapse_and_extinction_terminate():
    env = TherapyEnv(preset(**{**SMALL, "horizon": 400}, n_bounds=(0.97, 1.03)))
    env.reset(seed=0)
    for _ in range(400):
        obs, r, term, trunc, info = env.step(np.zeros(2))
        if term or trunc:
            break
    assert term and info["reason"] == "collapse"
    assert not (0.97 * 40 <= info["n"] <= 1.03 * 40)
    # the collapse is charged the worst per-step payment (f + all doses' cost) for every step left
    worst = 1.0 + 0.05 + 0.05
    assert r <= -worst * (400 - info["control_step"]) + 1e-9
    # full dose of the right therapy on a tiny droplet: extinction; the last step pays only its own cost
    env = TherapyEnv(preset(n0=40, f0=0.05, horizon=400, warmup=0.5))
    env.reset(seed=1)
    for _ in range(400):
        obs, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
        if term or trunc:
            break
    assert term and info["reason"] == "extinct" and obs[0] == 0.0
    assert r == pytest.approx(-0.05)  # f = 0 now, one therapy's dose cost; nothing is charged for the steps left
    with pytest.raises(RuntimeError, match="after the episode ended .'extinct'"):
        env.step(np.array([1.0, 0.0]))


def test_render_rgb_array():
    env = TherapyEnv(preset(**SMALL), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0.5, 1.0]))
    fr = env.render()
    assert fr.dtype == np.uint8 and fr.ndim == 3 and fr.shape[2] == 3
    assert len(np.unique(fr.reshape(-1, 3), axis=0)) >= 3  # two cell colours and edges
    with pytest.raises(ValueError, match="render_mode"):
        TherapyEnv(preset(**SMALL), render_mode="ansi")


def par_env(tumour=False, render_mode=None):
    return TherapyParallelEnv(preset(**SMALL), tumour=tumour, render_mode=render_mode)


@pytest.mark.parametrize("tumour", [False, True])
def test_pettingzoo_checkers(tumour):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(par_env(tumour), num_cycles=40)
        parallel_seed_test(lambda: par_env(tumour), num_cycles=40)
        render_test(lambda render_mode=None: parallel_to_aec(par_env(tumour, render_mode)))


def test_pettingzoo_zero_sum_and_multistep_determinism():
    def run(seed):
        env = par_env(tumour=True)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(3)
        trace = []
        while env.agents:
            acts = {a: env.action_space(a).sample() * 0 + rng.uniform(-1, 1, env.action_space(a).shape)
                    .clip(env.action_space(a).low, 1).astype(np.float32) for a in env.agents}
            obs, rew, term, trunc, info = env.step(acts)
            trace.append((obs, rew, term, trunc))
            assert rew["tumour"] == -rew["clinician_raise_a0"] == -rew["clinician_lower_p0"]
        return trace

    a, b = run(4), run(4)
    assert len(a) == SMALL["horizon"] or a[-1][2]["tumour"]
    for (o1, r1, *_), (o2, r2, *_) in zip(a, b):
        assert all(np.array_equal(o1[k], o2[k]) for k in o1) and r1 == r2
    env = par_env(tumour=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="tumour.*shape"):
        env.step({"tumour": np.zeros(3)})
    with pytest.raises(ValueError, match="not live agents"):
        env.step({"referee": np.zeros(1)})


@pytest.mark.parametrize("backend, channel", [("processes", "shared memory"), ("processes", "pipe"),
                                              ("processes", "oversized messages"), ("threads", None)])
def test_native_vector_env_matches_single_envs_and_autoresets(backend, channel, monkeypatch):
    from tissue_env.envs import transport
    from tissue_env.envs.vector_env import TherapyVectorEnv

    if channel == "pipe":  # what a machine other than x86 uses
        monkeypatch.setattr(transport, "SHARED_MEMORY", False)
    elif channel == "oversized messages":  # every message larger than the shared buffer: the pipe carries it
        monkeypatch.setattr(transport, "SHM_BYTES", 64)
    # 3 envs on 2 lanes: env 0 and 2 in this process, env 1 in a worker process (or thread)
    venv = gym.make_vec("tissue_env/Therapy-v0", num_envs=3, workers=2, backend=backend, **SMALL)
    if channel is not None:
        end = venv.unwrapped._lanes[0].end
        assert end.shm == (channel != "pipe") and (channel != "oversized messages" or len(end.out_buf) == 64)
    assert isinstance(venv.unwrapped, TherapyVectorEnv) and venv.unwrapped.backend == backend
    obs, info = venv.reset(seed=20)
    singles = [TherapyEnv(preset(**SMALL)) for _ in range(3)]
    ref = [e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]
    assert np.array_equal(obs, np.stack(ref))
    rng = np.random.default_rng(1)
    ended = np.zeros(3, bool)
    resets = 0
    for step in range(SMALL["horizon"] + 2):
        acts = rng.uniform(0, 1, (3, 2)).astype(np.float32)
        obs, r, term, trunc, info = venv.step(acts)
        for i, e in enumerate(singles):
            if ended[i]:  # NEXT_STEP autoreset: this step reset env i (its own RNG stream, as a single env's)
                o, _ = e.reset()
                resets += 1
                assert r[i] == 0.0 and not (term[i] or trunc[i]) and np.array_equal(obs[i], o)
                continue
            o, ri, te, tr, inf = e.step(acts[i])
            assert np.array_equal(obs[i], o) and r[i] == ri and te == term[i]
            assert tr == trunc[i] or (step + 1 == SMALL["horizon"] and trunc[i])
            assert info["n"][i] == inf["n"] and info["_n"][i]
        ended = term | trunc
    assert resets >= 3  # every env reached its horizon (or ended earlier) and was reset
    with pytest.raises(ValueError, match=r"actions\[1\] \(env 1\): action\[0\] \(therapy 'raise_a0'\) = nan"):
        venv.step(np.array([[0, 0], [np.nan, 0], [0, 0]], np.float32))
    with pytest.raises(ValueError, match=r"actions\[2\] \(env 2\): action\[1\]"):
        venv.step(np.array([[0, 0], [0, 0], [0, 2.0]], np.float32))
    with pytest.raises(ValueError, match=r"actions: 2 given; allowed: one per env \(3\)"):
        venv.step(np.zeros((2, 2), np.float32))
    # refused actions moved nothing: the next step still matches the single envs
    acts = np.full((3, 2), 0.25, np.float32)
    obs, *_ = venv.step(acts)
    for i, e in enumerate(singles):
        o = e.reset()[0] if ended[i] else e.step(acts[i])[0]
        assert np.array_equal(obs[i], o)
    venv.close()


def test_vector_env_worker_death_is_named_and_close_stops_workers():
    import os
    import signal

    venv = gym.make_vec("tissue_env/Therapy-v0", num_envs=2, workers=2, **SMALL).unwrapped  # a worker even on 1 CPU
    venv.reset(seed=0)
    assert venv.backend == "processes" and len(venv.worker_pids) == 1
    acts = np.full((2, 2), 0.5, np.float32)
    venv.step(acts)
    lane = venv._lanes[0]
    os.kill(lane.proc.pid, signal.SIGKILL)
    lane.proc.join(5)
    with pytest.raises(RuntimeError, match=rf"lane 1 \(worker pid {lane.proc.pid}, envs \[1\]\) died"):
        venv.step(acts)
    with pytest.raises(RuntimeError, match="unusable after an earlier failure"):
        venv.step(acts)
    venv.close()
    # spawn (macOS's and Windows' only start method): the config travels pickled
    other = gym.make_vec("tissue_env/Therapy-v0", num_envs=2, workers=2, context="spawn", **SMALL).unwrapped
    procs = [lane.proc for lane in other._lanes]
    obs, _ = other.reset(seed=1)
    ref = TherapyEnv(preset(**SMALL))
    assert np.array_equal(obs[1], ref.reset(seed=2)[0])
    other.close()
    assert procs and not any(p.is_alive() for p in procs)
    with pytest.raises(RuntimeError, match="closed"):
        other.step(acts)


def test_vector_env_render_matches_single_envs_and_bad_arguments_are_named():
    from tissue_env.envs.vector_env import TherapyVectorEnv

    venv = TherapyVectorEnv(2, preset="tissue_env/Therapy-v0", render_mode="rgb_array", workers=2, **SMALL)
    venv.reset(seed=3)
    venv.step(np.full((2, 2), 0.5, np.float32))
    frames = venv.render()
    for i in range(2):
        e = TherapyEnv(preset(**SMALL), render_mode="rgb_array")
        e.reset(seed=3 + i)
        e.step(np.full(2, 0.5, np.float32))
        assert np.array_equal(frames[i], e.render())
    venv.close()
    for kw, match in ((dict(workers=0), r"workers = 0 .*1\.\.num_envs = 2"), (dict(workers=3), "workers = 3"),
                      (dict(backend="mpi"), r"backend = 'mpi' .*'processes', 'threads'"),
                      (dict(spin=-1.0), r"spin = -1\.0 .*\[0, 1\] seconds"), (dict(n0=3), "n0"),
                      (dict(render_mode="human"), r"render_mode = 'human' is invalid for a vector env")):
        with pytest.raises(ValueError, match=match):
            TherapyVectorEnv(2, **kw)


def _vector_backend_in_pool_worker(_):
    from tissue_env.envs.vector_env import TherapyVectorEnv

    venv = TherapyVectorEnv(2, workers=2, **SMALL)
    obs, _ = venv.reset(seed=0)
    obs, *_ = venv.step(np.full((2, 2), 0.5, np.float32))
    venv.close()
    return venv.backend, obs


def test_vector_env_in_a_daemonic_process_falls_back_to_threads():
    import multiprocessing as mp

    with mp.get_context("fork").Pool(1) as pool:  # pool workers are daemonic: they may not start processes
        backend, obs = pool.map(_vector_backend_in_pool_worker, [0])[0]
    assert backend == "threads"
    ref = TherapyEnv(preset(**SMALL))
    ref.reset(seed=1)
    assert np.array_equal(obs[1], ref.step(np.full(2, 0.5, np.float32))[0])


def test_sb3_native_vec_env_matches_dummy_vec_env_and_trains():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from tissue_env.envs.sb3 import NativeVecEnv, make_sb3_vec_env

    native = NativeVecEnv("tissue_env/Therapy-v0", 3, workers=2, **SMALL)
    dummy = make_vec_env("tissue_env/Therapy-v0", n_envs=3, env_kwargs=SMALL)
    native.seed(7)
    dummy.seed(7)
    o1, o2 = native.reset(), dummy.reset()
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(2 * SMALL["horizon"] + 3):
        acts = rng.uniform(0, 1, (3, 2)).astype(np.float32)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = native.step(acts), dummy.step(acts)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert r1.dtype == np.float32
        for a, b in zip(i1, i2):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"] and a["n"] == b["n"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                ends += 1
                assert np.array_equal(a["terminal_observation"], b["terminal_observation"])
    assert ends >= 3
    assert native.get_attr("config")[0] == dummy.get_attr("config")[0]
    with pytest.raises(NotImplementedError, match="set_attr"):
        native.set_attr("config", None)
    with pytest.raises(ValueError, match=r"actions\[0\]"):
        native.step(np.full((3, 2), np.nan, np.float32))
    native.close()
    dummy.close()
    venv = make_sb3_vec_env("tissue_env/Therapy-v0", n_envs=2, seed=0, env_kwargs=SMALL)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert model.num_timesteps == 64 and len(model.ep_info_buffer) >= 1  # VecMonitor saw whole episodes
    venv.close()


def test_vector_infos_have_gymnasiums_layout():
    from gymnasium.vector import VectorEnv

    from tissue_env.envs.vector_env import TherapyVectorEnv

    venv = TherapyVectorEnv(3, workers=1, **SMALL)
    infos = [{"reason": r, "n": n, "f": n / 10, "ok": n > 40, "doses": np.array([n, 0.5]), "sub": {"a": n}}
             for r, n in (("running", 40), ("extinct", 41), ("running", 42))]
    ref = {}
    for k, info in enumerate(infos):
        ref = VectorEnv._add_info(venv, ref, info, k)
    fast = venv._infos(infos)

    def same(a, b):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], dict):
                same(a[k], b[k])
            else:
                assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    same(fast, ref)
    mixed = venv._infos([{"n": 1}, {"n": 2, "end": "fixed"}, {"n": 3}])  # an ended env's extra key
    assert mixed["_end"].tolist() == [False, True, False] and mixed["end"][1] == "fixed"
    venv.close()


def test_vector_env_sleeping_worker_is_woken_by_the_doorbell():
    import os
    import time

    from tissue_env.envs import transport, vector_env

    venv = vector_env.TherapyVectorEnv(2, workers=2, spin=0.001, **SMALL)
    venv.reset(seed=0)
    acts = np.full((2, 2), 0.5, np.float32)
    end = venv._lanes[0].end  # workers=2: a worker process even on one CPU
    times = []
    for _ in range(5):
        venv.step(acts)
        time.sleep(0.03)  # > spin: the worker gave up checking and sleeps on the pipe
        assert not end.shm or end.h[end.peer] == 1  # (off x86 the pipe itself wakes the worker)
        c = time.perf_counter()
        venv.step(acts)
        times.append(time.perf_counter() - c)
    # a step is ~1 ms at this size; a missed doorbell would leave the worker asleep for up to _NAP = 0.1 s
    assert np.median(times) < 0.5 * transport.NAP, times

    def cpu_seconds(pid):  # user + system time of a process (Linux)
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    if os.path.exists(f"/proc/{venv.worker_pids[0]}/stat"):  # an idle worker sleeps: it does not poll
        before = cpu_seconds(venv.worker_pids[0])
        time.sleep(1.0)
        assert cpu_seconds(venv.worker_pids[0]) - before < 0.1
    venv.close()


def test_vector_env_dict_observations_and_symmetric_actions_match_single_envs():
    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.envs.vector_env import TherapyVectorEnv

    # the image preset: dict observations (uint8 image + vector) and actions in [-1, 1]
    venv = TherapyVectorEnv(2, preset="tissue_env/TherapyImage-v0", workers=2, **SMALL)
    obs, _ = venv.reset(seed=4)
    singles = [make_registered("tissue_env/TherapyImage-v0", **SMALL) for _ in range(2)]
    ref = [e.reset(seed=4 + i)[0] for i, e in enumerate(singles)]
    rng = np.random.default_rng(2)
    for _ in range(4):
        for k in ("image", "vector"):
            assert obs[k].dtype == ref[0][k].dtype and np.array_equal(obs[k], np.stack([r[k] for r in ref]))
        acts = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        obs, *_ = venv.step(acts)
        ref = [e.step(a)[0] for e, a in zip(singles, acts)]
    venv.close()
