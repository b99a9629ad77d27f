"""What the RL clients users already run need from the envs and agents (issue 23, issue 24 point 7):
scripted agents that keep their own memory, small action overshoots clipped and gross ones refused, the
Gymnasium floor, make_vec's options, infos with stable keys (Minari), the PettingZoo door, clear answers to
odd actions."""
from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401  (registers the ids)
from agents import AdaptiveTherapy, ConstantDose, NoTherapy, Threshold, reference_policy
from tissue_env.envs import ENV_IDS, preset
from tissue_env.envs.codec import ACTION_TOL, ActionCodec
from tissue_env.envs.parallel_env import TherapyParallelEnv
from tissue_env.envs.tasks import TASK_CARDS
from tissue_env.envs.therapy_env import TherapyEnv
from tissue_env.envs.vector_env import TherapyVectorEnv
from tissue_env.evaluation import _make_env, evaluate, run_episode

SMALL = dict(n0=40, horizon=12, control_interval=0.5, warmup=0.5)
QUICK = dict(horizon=8, warmup=0.5)
TASK_IDS = [f"tissue_env/{card.id}" for card in TASK_CARDS.values()]
STATEFUL = {"tissue_env/TherapyResistance-v0": {}, "tissue_env/TherapyHidden-v0": {"predictor": "full"},
            "tissue_env/TherapyCollateral-v0": {}}


def plain_loop(env, agent, seed, forget=False):
    """The everyday loop: ``a, _ = agent.predict(obs)``, the state dropped (``forget``: and the agent's own
    memory wiped before every call, i.e. an agent without memory of its own, as before issue 23)."""
    obs, _ = env.reset(seed=seed)
    ret = 0.0
    while True:
        if forget:
            agent.reset()
        action, _ = agent.predict(obs)
        obs, r, term, trunc, _ = env.step(action)
        ret += r
        if term or trunc:
            return ret


# ------------------------------------------------------------ 1. agents keep their own memory
@pytest.mark.parametrize("task", list(STATEFUL))
def test_stateful_agent_gives_the_same_episode_with_state_dropped(task):
    env = _make_env(task, {"horizon": 40})
    agent = reference_policy(task, env.config, **STATEFUL[task])
    for seed in (0, 1):  # one agent for both episodes: the second found by its first observation (time 0)
        passed = run_episode(env, agent, seed)["return"]
        assert plain_loop(env, agent, seed) == passed
        # the check discriminates: without memory the reference policy is another controller
        assert plain_loop(env, agent, seed, forget=True) != passed


def test_memory_is_kept_per_batch_entry_in_a_vector_env_loop():
    task = "tissue_env/TherapyResistance-v0"
    venv = gym.make_vec(task, num_envs=2, horizon=30, workers=1, backend="threads")
    agent = reference_policy(task, venv.unwrapped.config)
    obs, _ = venv.reset(seed=5)
    rets, done = np.zeros(2), np.zeros(2, bool)
    while not done.all():
        action, _ = agent.predict(obs)  # state dropped; after an end the autoreset's observation is at time 0
        obs, r, term, trunc, _ = venv.step(action)
        rets += np.where(done, 0.0, r)
        done |= term | trunc
    venv.close()
    env = _make_env(task, {"horizon": 30})
    fresh = reference_policy(task, env.config)
    assert rets.tolist() == [run_episode(env, fresh, s)["return"] for s in (5, 6)]


@pytest.mark.parametrize("task", list(STATEFUL))
def test_vector_evaluation_still_matches_the_serial_one(task):
    def make(cfg):
        return reference_policy(task, cfg, **STATEFUL[task])

    serial = evaluate(make, task, seeds=[3, 4, 5], overrides={"horizon": 25})
    vector = evaluate(make, task, seeds=[3, 4, 5], overrides={"horizon": 25}, n_envs=2, workers=1)
    assert [r["return"] for r in vector] == [r["return"] for r in serial]


def test_a_new_batch_size_mid_episode_is_refused_clearly():
    cfg = preset(**SMALL)
    agent = Threshold(cfg, f_on=0.0, f_off=0.0)
    obs = np.zeros((2, len(agent.layout)))
    obs[:, -1] = 0.5  # mid-episode
    agent.predict(obs)
    with pytest.raises(ValueError, match="batch of 3 observation.*after batches of 2.*episode_start.*reset"):
        agent.predict(np.zeros((3, len(agent.layout))) + obs[:1])
    obs3 = np.zeros((3, len(agent.layout)))  # every entry at time 0: new episodes, nothing to mix up
    agent.predict(obs3)
    agent.predict(np.zeros((1, len(agent.layout))) + 0.5, episode_start=[True])
    for stateless in (NoTherapy(cfg), ConstantDose(cfg)):  # nothing remembered: any batch size
        stateless.predict(obs)
        stateless.predict(obs[0])


def test_parallel_adapter_uses_the_agents_memory():
    from agents import ParallelAdapter

    cfg = preset("resistance", horizon=30)
    env = TherapyParallelEnv(cfg)
    single = TherapyEnv(cfg)
    adapter = ParallelAdapter(AdaptiveTherapy(cfg))
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        ret = 0.0
        while env.agents:
            act, _ = adapter.predict(obs)
            obs, rew, *_ = env.step(act)
            ret += rew.get("clinician_" + cfg.therapies[0].name, 0.0)
        assert ret == plain_loop(single, AdaptiveTherapy(cfg), seed)


# ------------------------------------------------------------ 2. action bounds
@pytest.mark.parametrize("task", TASK_IDS)
def test_small_overshoots_are_clipped_gross_ones_refused(task):
    env = gym.make(task, **QUICK).unwrapped
    codec = env.codec
    k = codec.k
    assert (codec.lo, codec.hi) == (0.0, 1.0) and ACTION_TOL * (codec.hi - codec.lo) == codec.tol == 0.01
    assert codec.doses(np.full(k, -0.0036, np.float32)).tolist() == [0.0] * k  # d3rlpy's overshoot
    assert codec.doses(np.full(k, 1.01)).tolist() == [1.0] * k
    for bad in (-0.0101, 1.5, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match=r"action\[0\] \(therapy '.*'\) = .* is invalid .*allowed: \[0, 1\] "
                                             r"\(overshoots up to 0.01 are clipped\)"):
            codec.doses(np.full(k, bad))
    env.reset(seed=0)
    obs, *_ = env.step(np.full(k, -0.0036, np.float32))   # the env steps, with dose 0
    assert env.core.doses.tolist() == [0.0] * k


def test_tolerance_scales_with_the_box_in_every_env():
    sym = ActionCodec(preset(action="symmetric"))
    assert sym.doses([-1.02, 1.02]).tolist() == [0.0, 1.0]
    with pytest.raises(ValueError, match=r"allowed: \[-1, 1\] \(overshoots up to 0.02"):
        sym.doses([-1.03, 0.0])
    venv = TherapyVectorEnv(2, preset="tissue_env/Therapy-v0", workers=1, backend="threads", **SMALL)
    assert venv.doses(np.array([[-0.005, 1.005], [0.5, 0.5]])) == [[0.0, 1.0], [0.5, 0.5]]
    with pytest.raises(ValueError, match=r"actions\[1\] \(env 1\): action\[0\].*= -0.5 is invalid"):
        venv.doses(np.array([[0.0, 0.0], [-0.5, 0.0]]))
    venv.close()
    par = TherapyParallelEnv(preset(**SMALL), tumour=True)
    par.reset(seed=0)
    assert par._validated("clinician_raise_a0", [-0.005]).tolist() == [0.0]
    assert par._validated("tumour", [1.015]).tolist() == [1.0]
    with pytest.raises(ValueError, match=r"'clinician_raise_a0'.*= -0.5 is invalid; allowed: \[0, 1\]"):
        par._validated("clinician_raise_a0", [-0.5])


@pytest.mark.parametrize("task", ["tissue_env/TherapyResistance-v0", "tissue_env/TherapyHidden-v0"])
def test_sb3_checker_warns_only_about_the_asymmetric_box(task):
    """What docs/envs.md says: on the [0, 1] ids SB3's check_env gives one piece of advice (a symmetric box),
    nothing else; with action="symmetric" it is silent (tests/test_tasks.py, every task)."""
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(task, **QUICK).unwrapped, warn=True)
    msgs = [str(w.message) for w in caught]
    assert msgs and all("symmetric" in m and "Box" in m for m in msgs), msgs


# ------------------------------------------------------------ 5. stable info keys, Minari
@pytest.mark.parametrize("env_id", ["tissue_env/Therapy-v0", "tissue_env/TherapyHidden-v0",
                                    "tissue_env/TherapyToxicity-v0"])
def test_every_info_has_the_same_keys(env_id):
    env = gym.make(env_id, **{**QUICK, "horizon": 4})
    _, info = env.reset(seed=0)
    keys = list(info)
    assert info["end"] == "" and info["error"] == ""
    while True:
        *_, term, trunc, info = env.step(env.action_space.sample())
        assert list(info) == keys
        if term or trunc:
            break
    assert info["end"] == info["reason"] != "running"


def test_vector_and_parallel_infos_keep_their_keys():
    venv = TherapyVectorEnv(2, preset="tissue_env/Therapy-v0", workers=1, backend="threads",
                            **{**SMALL, "horizon": 2})
    _, info0 = venv.reset(seed=0)
    for _ in range(3):  # through an end and the autoreset
        *_, info = venv.step(np.zeros((2, 2), np.float32))
        assert set(info) == set(info0)
    venv.close()
    par = TherapyParallelEnv(preset(**{**SMALL, "horizon": 2}))
    _, infos = par.reset(seed=0)
    assert "end" not in infos["clinician_raise_a0"]  # SuperSuit merges the reset's info over the last step's
    steps = []
    while par.agents:
        steps.append(par.step({a: np.zeros(1, np.float32) for a in par.agents})[4]["clinician_raise_a0"])
    assert len({tuple(i) for i in steps}) == 1 and steps[-1]["end"] == "horizon"


def test_minari_records_infos_and_reloads(tmp_path, monkeypatch):
    import h5py  # noqa: F401  ([test] installs minari[create,hdf5]: h5py and jax with it; a broken install fails)
    import jax  # noqa: F401
    import minari
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    from minari import DataCollector

    env = DataCollector(gym.make("tissue_env/TherapyToxicity-v0", **{**QUICK, "horizon": 4}), record_infos=True)
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        while True:
            *_, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                break
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # minari's advice on description and eval_env
        env.create_dataset(dataset_id="tissue_env/toxicity/random-v0", algorithm_name="random",
                           author="tests", author_email="tests@example.org", code_permalink="tests/test_clients.py")
    env.close()
    ds = minari.load_dataset("tissue_env/toxicity/random-v0")
    assert ds.total_episodes == 3
    for ep in ds.iterate_episodes():
        n = len(ep.rewards)
        assert len(ep.infos["reason"]) == n + 1 and ep.infos["doses"].shape == (n + 1, 1)  # reset + each step
        assert ep.infos["end"][-1] == ep.infos["reason"][-1] and set(ep.infos["end"][:-1]) == {b""}
        assert ep.infos["toxicity"].shape == (n + 1,)


# ------------------------------------------------------------ 7. odd actions get clear answers
def test_odd_actions_are_accepted_when_unambiguous_or_refused_clearly():
    disc = ActionCodec(preset(action="discrete"))
    for ok in (4, np.int64(4), 4.0, [4], (4,), np.array([4]), np.array([[4]]), 10 ** 0 * 4):
        assert disc.doses(ok).tolist() == [0.5, 0.5]
    for bad, why in ((3.5, "not an integer"), (True, "not a number"), ([4, 0], "2 elements"),
                     (1e30, "out of range"), (9, "out of range"), (np.nan, "not an integer"),
                     ([[4, 1], [3]], "elements")):
        with pytest.raises(ValueError, match=rf"{why}\).*allowed: an integer in \[0, 8\]"):
            disc.doses(bad)
    assert disc.doses_batch([[4], [3]]).tolist() == [[0.5, 0.5], [0.0, 0.5]]
    with pytest.raises(ValueError, match=r"actions\[0\] \(env 0\): action = 1e\+30 is invalid \(out of range\)"):
        disc.doses_batch([1e30, 0])
    with pytest.raises(ValueError, match=r"actions = 4 is one action; allowed: a batch with one action per env"):
        disc.doses_batch(4)
    box = ActionCodec(preset())
    with pytest.raises(ValueError, match=r"actions\[1\] \(env 1\): action has shape \(1,\)"):
        box.doses_batch([[0.5, 0.5], [0.5]])  # ragged: numpy's message named nothing
    masked = np.ma.masked_array([0.2, 9.0], mask=[False, True])
    with pytest.raises(ValueError, match=r"masked element\(s\) at \[\[1\]\]"):
        box.doses(masked)
    with pytest.raises(ValueError, match="masked"):
        box.doses_batch(np.ma.masked_array([[0.2, 0.1], [0.3, 9.0]], mask=[[0, 0], [0, 1]]))
    with pytest.raises(ValueError, match="masked"):
        disc.doses_batch(np.ma.masked_array([4, 3], mask=[0, 1]))
    assert box.doses(np.ma.masked_array([0.2, 0.3], mask=False)).tolist() == [0.2, 0.3]  # nothing masked
    for big in ([1e30, 0], [10 ** 30, 0], np.array([10 ** 30, 0], dtype=object)):
        with pytest.raises(ValueError, match=r"action\[0\] \(therapy 'raise_a0'\) = 1e\+30 is invalid \(out of range"):
            box.doses(big)
    with pytest.raises(ValueError, match=r"action\[0\].* = inf is invalid \(not a finite number\)"):
        box.doses([10 ** 400, 0])
    with pytest.raises(ValueError, match=r"actions\[0\] \(env 0\): action\[0\].*1e\+30"):
        box.doses_batch([[10 ** 30, 0], [0, 0]])


def test_vector_env_takes_a_discrete_batch_and_refuses_a_scalar():
    venv = TherapyVectorEnv(2, preset="tissue_env/TherapyDiscrete-v0", workers=1, backend="threads", **SMALL)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="is one action"):
        venv.step(4)
    venv.step([4, 3])
    venv.step(np.array([[4], [3]]))
    venv.close()


def test_evaluate_with_no_seeds_returns_no_records_on_every_path():
    assert evaluate(NoTherapy, "tissue_env/Therapy-v0", seeds=[], overrides=SMALL) == []
    assert evaluate(NoTherapy, "tissue_env/Therapy-v0", seeds=[], overrides=SMALL, n_envs=2) == []


def test_ids_cover_the_registered_tasks():
    assert set(TASK_IDS) <= set(ENV_IDS)


# ------------------------------------------------------------ 4. make_vec's options
def _same(a, b, where="info"):
    if isinstance(a, dict):
        assert set(a) == set(b), (where, sorted(set(a) ^ set(b)))
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert np.array_equal(a, b), (where, a, b)


@pytest.mark.parametrize("mode", ["SameStep", "Disabled"])
def test_autoreset_modes_match_gymnasiums_sync_vector_env(mode):
    from gymnasium.vector import AutoresetMode

    kw = {**SMALL, "horizon": 2}
    native = gym.make_vec("tissue_env/Therapy-v0", num_envs=2, autoreset_mode=mode, workers=1, backend="threads",
                          **kw)
    sync = gym.make_vec("tissue_env/Therapy-v0", num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode(mode)}, **kw)
    assert native.metadata["autoreset_mode"] is AutoresetMode(mode) is sync.metadata["autoreset_mode"]
    outs = [v.reset(seed=3) for v in (native, sync)]
    _same(outs[0][0], outs[1][0], "obs")
    _same(outs[0][1], outs[1][1])
    act = np.full((2, 2), 0.5, np.float32)
    for t in range(5):
        if mode == "Disabled" and t == 2:  # both ended at the horizon: stepping again is refused, reset them
            with pytest.raises(ValueError, match=r"env\(s\) \[0, 1\] ended.*DISABLED.*reset_mask"):
                native.step(act)
            mask = np.array([True, False])
            outs = [v.reset(options={"reset_mask": mask}) for v in (native, sync)]
            _same(outs[0][0][0], outs[1][0][0], "obs")
            _same(outs[0][1], outs[1][1])
            outs = [v.reset(options={"reset_mask": ~mask}) for v in (native, sync)]
        else:
            outs = [v.step(act) for v in (native, sync)]
        for x, y in zip(*outs):
            _same(x, y, f"step {t}")
        if mode == "SameStep" and t == 1:
            assert outs[0][4]["_final_obs"].all() and (outs[0][4]["final_info"]["end"] == "horizon").all()
    native.close()
    sync.close()


def test_make_vec_options_follow_gymnasium_or_say_what_to_do():
    from gymnasium.vector import AutoresetMode

    with pytest.raises(ValueError, match=r"autoreset_mode = 'soon' is invalid; allowed: .*NextStep"):
        gym.make_vec("tissue_env/Therapy-v0", num_envs=2, autoreset_mode="soon", **SMALL)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['copy'\]; allowed: the vector env's own .*workers"):
        gym.make_vec("tissue_env/Therapy-v0", num_envs=2, copy=False, **SMALL)
    with pytest.raises(gym.error.Error, match="only through kwargs"):  # Gymnasium's own refusal, before us
        gym.make_vec("tissue_env/Therapy-v0", num_envs=2, vector_kwargs={"workers": 1})
    venv = tissue_env.make_vec("tissue_env/Therapy-v0", num_envs=2, vector_kwargs={
        "workers": 1, "backend": "threads", "autoreset_mode": AutoresetMode.SAME_STEP}, **SMALL)
    assert venv.unwrapped.workers == 1 and venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    venv.close()
    with pytest.raises(ValueError, match=r"wrappers = .*vectorization_mode='sync' or 'async'"):
        tissue_env.make_vec("tissue_env/Therapy-v0", num_envs=2, wrappers=[gym.wrappers.FlattenObservation])
    with pytest.raises(ValueError, match=r"\['workers'\] given both"):
        tissue_env.make_vec("tissue_env/Therapy-v0", num_envs=2, workers=1, vector_kwargs={"workers": 1})
    sync = tissue_env.make_vec("tissue_env/Therapy-v0", num_envs=2, vectorization_mode="sync",
                               wrappers=[gym.wrappers.FlattenObservation], **SMALL)
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    sync.close()


# ------------------------------------------------------------ 6. the PettingZoo door
@pytest.mark.parametrize("task", TASK_IDS + ["tissue_env/TherapyEasy-v0"])
def test_make_parallel_passes_pettingzoos_parallel_api_test(task):
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(tissue_env.make_parallel(task, **QUICK), num_cycles=10)
    env = tissue_env.make_parallel(task, tumour=True, **QUICK)
    assert env.config == preset(task, **QUICK) and "tumour" in env.possible_agents


def test_preset_takes_registered_ids_and_all_agents_end_together():
    assert preset("tissue_env/TherapyCollateral-v0") == preset("collateral")
    with pytest.raises(ValueError, match=r"preset = 'tissue_env/Nope-v0' is invalid; allowed: a preset name .* or a "
                                         r"registered id"):
        preset("tissue_env/Nope-v0")
    with pytest.raises(ValueError, match="action = 'discrete' is invalid for TherapyParallelEnv"):
        tissue_env.make_parallel("tissue_env/TherapyDiscrete-v0")
    env = tissue_env.make_parallel("tissue_env/TherapyResistance-v0", tumour=True, horizon=3, warmup=0.5)
    env.reset(seed=0)
    while env.agents:  # why SuperSuit's black_death_v3 is not needed: nobody leaves before the others
        live = list(env.agents)
        _, _, terms, truncs, _ = env.step({a: env.action_space(a).sample() for a in live})
        assert set(terms) == set(truncs) == set(live)
        assert len(set(terms.values())) == 1 and len(set(truncs.values())) == 1
        assert env.agents in ([], live) and (env.agents == []) == (any(terms.values()) or any(truncs.values()))


# ------------------------------------------------------------ 3. the Gymnasium floor
@pytest.mark.slow
def test_the_vector_envs_work_on_the_gymnasium_floor(tmp_path):
    """pyproject's floor (``gymnasium>=X``) installed (``pip install --target``, no dependencies: the rest of
    this environment is reused) and put first on the path of a subprocess that runs tests/_gymnasium_floor.py.
    Under CI (``CI`` set, as .ci/run is run) a failed fetch fails the test: CI reaches the package index, so a
    skip there would pass without the floor ever being checked; elsewhere (a machine offline) it skips."""
    import os
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    floor = re.search(r'"gymnasium>=([0-9.]+)', (root / "pyproject.toml").read_text()).group(1)
    version = floor if floor.count(".") == 2 else floor + ".0"
    target = tmp_path / "floor"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                          f"gymnasium=={version}"], capture_output=True, text=True, timeout=300)
    if pip.returncode != 0:
        why = f"pip could not install gymnasium=={version}: {pip.stderr.strip()[-300:]}"
        if os.environ.get("CI", "").lower() not in ("", "0", "false", "no"):
            pytest.fail(f"{why} (CI is set: the floor must be checked, not skipped)")
        pytest.skip(why)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), str(root)])}
    run = subprocess.run([sys.executable, str(root / "tests" / "_gymnasium_floor.py"), version], env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and f"floor ok {version}" in run.stdout, run.stdout[-2000:] + run.stderr[-4000:]


def test_the_installed_gymnasium_lies_in_the_declared_range():
    """Offline, every run: the Gymnasium this suite runs on satisfies pyproject's requirement (the floor test
    above checks the floor itself)."""
    import re
    from importlib.metadata import version
    from pathlib import Path

    from packaging.specifiers import SpecifierSet

    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    spec = SpecifierSet(re.search(r'"gymnasium(>=[^"]+)"', text).group(1))
    assert version("gymnasium") in spec, (version("gymnasium"), str(spec))


def test_vector_envs_take_the_fidelity_level_of_a_preset():
    """``fidelity=`` is a preset's option, not a config field: the native vector env (and SB3's NativeVecEnv,
    what train_sb3 builds from ``--env-kwargs '{"fidelity": "faster"}'``) take it with a preset id and give
    the single env's episodes; with a config it is refused."""
    import gymnasium as gym

    from tissue_env.envs import preset
    from tissue_env.envs.sb3 import make_sb3_vec_env
    from tissue_env.envs.vector_env import TherapyVectorEnv

    tid = "tissue_env/TherapyEasy-v0"
    venv = TherapyVectorEnv(2, preset=tid, workers=1, fidelity="faster")
    try:
        assert venv.config.dt == preset(tid, fidelity="faster").dt != preset(tid).dt
        obs, _ = venv.reset(seed=3)
    finally:
        venv.close()
    np.testing.assert_array_equal(obs[1], gym.make(tid, fidelity="faster").reset(seed=4)[0])
    sb3venv = make_sb3_vec_env(tid, n_envs=2, env_kwargs={"fidelity": "faster", "patients": "train"}, workers=1)
    sb3venv.close()
    with pytest.raises(ValueError, match="fidelity"):
        TherapyVectorEnv(2, config=preset(tid), workers=1, fidelity="faster")
