"""Agents on one call: every agent through the same loop on every registered
env, the predictors' signs, the PettingZoo adapter, and SB3 training."""
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401
from agents import (
    SCRIPTED,
    ConstantDose,
    MeanField,
    MixturePredictor,
    NoTherapy,
    ParallelAdapter,
    Threshold,
    action_from_doses,
    load_sb3,
)
from tissue_env.envs import ENV_IDS, preset
from tissue_env.envs.parallel_env import TherapyParallelEnv

ROOT = Path(__file__).resolve().parents[1]
FAST = dict(n0=40, horizon=6, control_interval=0.5, warmup=0.5)
MIX = dict(levels=2, n=40, equil=1.0, samples=3, reps=2)  # a cheap mixture predictor for the loop tests


def make_agents(cfg, cache):
    exact = [MeanField(cfg)] if cfg.observation != "biopsy" else []  # it reads exact per-type means
    return [NoTherapy(cfg), ConstantDose(cfg), Threshold(cfg, f_on=0.0, f_off=0.0), *exact,
            MixturePredictor(cfg, cache_dir=cache, **MIX)]


def run_episode(env, agent, seed):
    obs, info = env.reset(seed=seed)
    state, start, ret = None, True, 0.0
    while True:
        action, state = agent.predict(obs, state, np.array([start]), deterministic=True)
        start = False
        obs, r, term, trunc, info = env.step(action)
        ret += r
        if term or trunc:
            return ret, info


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_every_agent_runs_the_same_loop_on_every_env(env_id, tmp_path):
    env = gym.make(env_id, **FAST)
    cfg = env.unwrapped.config
    for agent in make_agents(cfg, tmp_path):
        ret, info = run_episode(env, agent, seed=0)
        assert np.isfinite(ret) and info["reason"] in ("horizon", "extinct", "fixed", "collapse", "progression",
                                                       "toxicity")
    # a batch of observations (a vector env's) gives a batch of actions
    venv = gym.make_vec(env_id, num_envs=2, **FAST)
    obs, _ = venv.reset(seed=0)
    for agent in make_agents(cfg, tmp_path):
        acts, _ = agent.predict(obs, episode_start=np.array([True, True]))
        venv.step(acts)
    venv.close()


def test_agents_reject_observations_of_the_wrong_shape(tmp_path):
    cfg = preset(**FAST)
    for agent in make_agents(cfg, tmp_path):
        with pytest.raises(ValueError, match=r"shape \(5,\); allowed: \(13,\)"):
            agent.predict(np.zeros(5))
        with pytest.raises(ValueError, match="NaN"):
            agent.predict(np.full(13, np.nan))
    with pytest.raises(ValueError, match="doses"):
        ConstantDose(cfg, [2.0, 0.0])
    with pytest.raises(ValueError, match="observation = 'image'"):
        NoTherapy(preset(observation="image"))


def test_actions_follow_the_env_action_space():
    d = [1.0, 0.5]
    assert action_from_doses(preset(), d).tolist() == [1.0, 0.5]
    assert action_from_doses(preset(action="symmetric"), d).tolist() == [1.0, 0.0]
    assert action_from_doses(preset(action="discrete", dose_levels=3), d) == 2 + 1 * 3


def test_threshold_has_hysteresis():
    cfg = preset(**FAST)
    ag = Threshold(cfg, f_on=0.3, f_off=0.1)
    obs = np.zeros(13)
    obs[-1] = 0.5  # mid-episode: time_fraction 0 would mark each call an episode's first observation
    seq = []
    state = None
    for f in (0.2, 0.35, 0.2, 0.05, 0.2):
        obs[0] = f
        a, state = ag.predict(obs, state)
        seq.append(a[0])
    assert seq == [0, 1, 1, 0, 0]


def test_predictors_get_the_sign_of_an_a0_mutant(tmp_path):
    cfg = preset()  # mutant a0 = 0.8 in a resident of a0 = 1: it invades without therapy
    mp = MixturePredictor(cfg, cache_dir=tmp_path, levels=3, n=100, equil=5.0, samples=10, reps=2)
    table = dict((d, s) for d, s, _ in mp.table)
    assert table[(0.0, 0.0)] > 0.05  # no dose: the smaller-area mutant is favoured
    assert table[(1.0, 0.0)] < 0  # full raise_a0 (a0_m = 1.2 > 1.04): disfavoured
    assert table[(1.0, 0.0)] < table[(0.5, 0.0)] < table[(0.0, 0.0)]
    # cached on disk: a second predictor does not simulate again
    again = MixturePredictor(cfg, cache_dir=tmp_path, levels=3, n=100, equil=5.0, samples=10, reps=2)
    assert again.table == mp.table and again.build_seconds < 0.5 * mp.sim_seconds
    mf = MeanField(cfg)
    s = mf.s_table(mf.c_from(np.r_[0.2, 1, 1.0, 0.9, 3.8, 3.6, 3.8, 3.8, 0, 0, 0, 0, 0]))
    assert s[0] > 0 and s[np.argmax(mf.grid[:, 0] - mf.grid[:, 1])] < 0


def test_mixture_cache_is_keyed_by_the_simulator_source(tmp_path, monkeypatch):
    # a physics change must never be answered from the cache: the key holds the simulator's source stamp
    import agents.mixture as mix
    import tissue_env.sim._jit as jit

    cfg = preset()
    kw = dict(cache_dir=tmp_path, levels=2, n=64, equil=1.0, samples=2, reps=1)
    MixturePredictor(cfg, **kw)
    files = set(tmp_path.rglob("*.json"))
    MixturePredictor(cfg, **kw)
    assert set(tmp_path.rglob("*.json")) == files               # same source: served from the cache
    monkeypatch.setattr(jit, "sim_stamp", lambda: "0123456789abcdef")
    assert mix._code_stamp().startswith("0123456789abcdef")
    MixturePredictor(cfg, **kw)
    assert len(set(tmp_path.rglob("*.json")) - files) >= 4     # another source: computed again, new entries


def test_parallel_adapter_drives_the_pettingzoo_env():
    cfg = preset(**FAST)
    env = TherapyParallelEnv(cfg, tumour=True)
    ad = ParallelAdapter(ConstantDose(cfg, [1.0, 0.0]), tumour=NoTumourMove(len(cfg.tumour_shifts)))
    obs, _ = env.reset(seed=0)
    while env.agents:
        acts, _ = ad.predict(obs)
        assert set(acts) == set(env.agents)
        obs, rew, term, trunc, info = env.step(acts)
    assert info["clinician_raise_a0"]["doses"].tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="dict"):
        ad.predict(np.zeros(13))


class NoTumourMove:
    def __init__(self, m):
        self.m = m

    def predict(self, obs, deterministic=True):
        return np.zeros(self.m, np.float32), None


@pytest.mark.slow
def test_constant_right_therapy_beats_no_therapy():
    env = gym.make("tissue_env/TherapyEasy-v0")
    cfg = env.unwrapped.config
    treated = [run_episode(env, ConstantDose(cfg, [1.0, 0.0]), s) for s in range(6)]
    untreated = [run_episode(env, NoTherapy(cfg), s) for s in range(6)]
    assert sum(i["reason"] == "extinct" for _, i in treated) >= 4
    assert sum(i["reason"] == "extinct" for _, i in untreated) == 0
    assert np.mean([r for r, _ in treated]) > np.mean([r for r, _ in untreated]) + 10


@pytest.mark.slow
def test_ppo_learns_on_the_easy_scene_and_resumes(tmp_path):
    out = tmp_path / "ppo"
    cmd = [sys.executable, "-m", "tissue_env.training.sb3", "--algo", "PPO",
           "--env", "tissue_env/TherapyEasy-v0",
           "--timesteps", "4096", "--n-envs", "2", "--vec", "native", "--eval-freq", "2048", "--eval-episodes", "2",
           "--checkpoint-freq", "2048", "--algo-kwargs", '{"n_steps": 256, "batch_size": 128, "learning_rate": 0.001}',
           "--out", str(out), "--no-progress"]
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True)
    meta = json.loads((out / "final.json").read_text())
    assert meta["algo"] == "PPO" and meta["timesteps"] == 4096
    assert list((out / "tb").rglob("events.out.tfevents.*")) and (out / "eval" / "evaluations.npz").exists()
    model = load_sb3(out / "final.zip")
    env = gym.make("tissue_env/TherapyEasy-v0")
    cfg = env.unwrapped.config

    class Untrained:  # the initial policy's mean action: half a dose of both therapies
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros(2, np.float32), None

    seeds = range(100, 108)
    ret = {name: np.mean([run_episode(env, ag, s)[0] for s in seeds])
           for name, ag in (("ppo", model), ("none", NoTherapy(cfg)), ("untrained", Untrained()))}
    assert ret["ppo"] > ret["untrained"] + 5 and ret["ppo"] > ret["none"] + 10, ret
    # resume from the checkpoint at 2048 steps: the counter carries on
    ckpt = out / "checkpoints" / "rl_model_2048_steps.zip"
    assert ckpt.exists()
    subprocess.run(cmd[:-3] + ["--out", str(tmp_path / "resumed"), "--resume", str(ckpt), "--timesteps", "1024",
                               "--no-progress"], check=True, cwd=ROOT, capture_output=True)
    assert json.loads((tmp_path / "resumed" / "final.json").read_text())["timesteps"] == 2048 + 1024


def test_scripted_registry_is_complete():
    assert set(SCRIPTED) == {"no_therapy", "constant", "threshold", "mean_field", "mixture"}


def test_supersuit_truncation_is_restored_for_sb3():
    import supersuit as ss

    from tissue_env.training.multiagent import RestoreTruncation

    env = ss.agent_indicator_v0(TherapyParallelEnv(preset(action="symmetric", **{**FAST, "horizon": 3}),
                                                   tumour=True), type_only=False)
    venv = RestoreTruncation(ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0,
                                                   base_class="stable_baselines3"))
    venv.seed(3)
    venv.reset()
    for _ in range(3):
        obs, rew, dones, infos = venv.step(np.zeros((venv.num_envs, 1), np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)  # the horizon: bootstrap, not an end
    assert all("terminal_observation" in i for i in infos)
    assert rew[-1] == -rew[0]  # the tumour (last agent) is zero-sum against the clinicians


def test_phenotype_inference_skips_the_first_biopsies_it_is_told_to():
    from agents import PhenotypeInference

    def first_doses(skip, seed=1000, steps=12):
        env = gym.make("tissue_env/TherapyHidden-v0")
        agent = PhenotypeInference(env.unwrapped.config, predictor="full", skip=skip, cut=-0.05)
        ix = agent.ix
        obs, _ = env.reset(seed=seed)
        state, start, read, dosed_at = None, True, [], None
        for t in range(steps):
            if obs[ix["biopsy_new"]] > 0.5 and obs[ix["biopsy_f_m"]] > 0:
                read.append((t, float(obs[ix["biopsy_area_m"]] - obs[ix["biopsy_area_r"]])))
            action, state = agent.predict(obs, state, np.array([start]))
            start = False
            obs, _, _, _, info = env.step(action)
            if dosed_at is None and np.max(info["doses"]) > 0:     # the doses the env gave, not the action
                dosed_at = (t, np.asarray(info["doses"], float))
        return read, dosed_at, agent

    read, dosed, _ = first_doses(0)
    assert dosed[0] == read[0][0]              # the default reads the biopsy taken at reset and doses at once
    read, dosed, agent = first_doses(1)
    assert len(read) >= 2 and dosed[0] == read[1][0]   # skip=1 waits for the next biopsy with mutant cells
    # and calls the phenotype from that biopsy's gap alone: the therapy targeting the call, fully
    call = "a0" if read[1][1] < -0.05 else "p0"
    target = agent.target[call]
    assert dosed[1][target] > 0 and dosed[1][1 - target] == 0
    for bad in (-1, 0.5, True, "1"):
        with pytest.raises(ValueError, match="skip"):
            PhenotypeInference(gym.make("tissue_env/TherapyHidden-v0").unwrapped.config, skip=bad)
