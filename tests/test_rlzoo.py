"""Training with the tools RL users run: RL Zoo on the task ids with the shipped hyper-parameter files, and
every training path leaving the env lanes their cores (one torch thread by default, stated in the run)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rl_zoo3  # noqa: F401  ([test] installs it and stable_baselines3: a broken install fails, not skips)
import stable_baselines3  # noqa: F401
import torch

from tissue_env.training import rlzoo

ROOT = Path(__file__).resolve().parents[1]
TOX = "tissue_env/TherapyToxicity-v0"


@pytest.mark.parametrize("algo", sorted(rlzoo.FILES))
def test_the_shipped_rl_zoo_files_are_the_zoo_settings(algo):
    """tissue_env/hyperparams/<algo>.yml is exactly what rlzoo.render writes from the zoo's settings, and names
    every registered task id (SAC: every id with continuous actions)."""
    import yaml

    from tissue_env.envs import ENV_IDS

    shipped = (rlzoo.FOLDER / f"{algo}.yml").read_text()
    assert shipped == rlzoo.render(algo), "run: python -m tissue_env.training.rlzoo"
    entries = yaml.safe_load(shipped)
    want = {i for i, name in ENV_IDS.items() if not (algo == "sac" and name == "discrete")}
    assert set(entries) == want
    tox = entries[TOX]
    assert tox["env_kwargs"]["patients"] == "train"
    assert tox["callback"] == ["tissue_env.training.TorchThreads",
                               {"tissue_env.training.ScaleTrainingReward": {"scale": 0.1}}]
    assert "env_wrapper" not in tox   # an env_wrapper would scale enjoy's and the eval env's returns too
    assert (algo == "ppo") == ("normalize" in tox)
    # the python-package form RL Zoo's --conf-file takes (from any folder) holds the same entries
    import importlib

    assert importlib.import_module(f"tissue_env.hyperparams.{algo}").hyperparams == entries


def test_the_training_reward_scale_reaches_the_learner_only():
    """ScaleTrainingReward wraps the training env once (also across learn() calls): the learner sees 0.1 of the
    task's rewards, the env and its Monitor the task's own."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import tissue_env  # noqa: F401
    from tissue_env.training import ScaleTrainingReward, VecScaleReward

    venv = make_vec_env("tissue_env/TherapyEasy-v0", n_envs=1, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, device="cpu", seed=0)
    model.learn(16, callback=ScaleTrainingReward(0.1))
    model.learn(16, callback=ScaleTrainingReward(0.1), reset_num_timesteps=False)
    assert isinstance(model.env, VecScaleReward) and model.env.venv is venv
    seen, real = [], venv.step_wait

    def spy():
        out = real()
        seen.append(out[1].copy())
        return out

    venv.step_wait = spy
    model.env.reset()
    _, scaled, _, _ = model.env.step(np.ones((1, *venv.action_space.shape), np.float32))
    assert seen and seen[-1][0] != 0 and scaled[0] == pytest.approx(0.1 * seen[-1][0])
    with pytest.raises(ValueError, match="ScaleTrainingReward.scale"):
        ScaleTrainingReward(0.0)


def test_torch_threads_default_to_one_and_the_callback_sets_them(monkeypatch):
    from stable_baselines3 import PPO

    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.training import THREADS_ENV, TorchThreads, torch_threads

    before = torch.get_num_threads()
    try:
        monkeypatch.delenv(THREADS_ENV, raising=False)
        torch.set_num_threads(2)
        assert torch_threads() == 1 == torch.get_num_threads()
        monkeypatch.setenv(THREADS_ENV, "2")
        assert torch_threads() == 2
        monkeypatch.setenv(THREADS_ENV, "two")
        with pytest.raises(ValueError, match=THREADS_ENV):
            torch_threads()
        monkeypatch.delenv(THREADS_ENV)
        torch.set_num_threads(2)
        model = PPO("MlpPolicy", make_registered("tissue_env/TherapyEasy-v0"), n_steps=16, batch_size=16,
                    n_epochs=1, device="cpu", seed=0)
        cb = TorchThreads()
        model.learn(16, callback=cb)
        assert cb.threads == 1 == torch.get_num_threads()
    finally:
        torch.set_num_threads(before)


def test_train_sb3_trains_on_training_patients_with_one_torch_thread(tmp_path, monkeypatch):
    """The documented entry: one torch thread by default, training patients, validation patients for its
    evaluations, all written in final.json."""
    from tissue_env.training import THREADS_ENV
    from tissue_env.training import sb3 as train_sb3

    monkeypatch.delenv(THREADS_ENV, raising=False)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        meta = train_sb3.main(["--algo", "PPO", "--env", "tissue_env/TherapyEasy-v0", "--timesteps", "64",
                               "--algo-kwargs", '{"n_steps": 32, "batch_size": 32, "n_epochs": 1}',
                               "--eval-freq", "0", "--eval-episodes", "1", "--no-progress", "--norm-obs",
                               "--reward-scale", "0.1", "--out", str(tmp_path)])
        saved = json.loads((tmp_path / "final.json").read_text())
        assert meta["torch_threads"] == saved["torch_threads"] == 1 == torch.get_num_threads()
        assert saved["patients"] == "train" and saved["eval_patients"] == "valid"
        assert saved["env_kwargs"]["patients"] == "train" and saved["reward_scale"] == 0.1
        assert (tmp_path / "vecnormalize.pkl").exists() and len(saved["obs_norm"]["mean"]) > 0
    finally:
        torch.set_num_threads(before)


@pytest.mark.slow
def test_rl_zoo_trains_and_replays_a_task_id_with_the_shipped_file(tmp_path):
    """``python -m rl_zoo3.train --algo ppo --env <task id> --gym-packages tissue_env --conf-file
    tissue_env.hyperparams.ppo`` from a folder outside the checkout, then ``rl_zoo3.enjoy`` on the saved run: its
    printed episode returns are the task's own (those its Monitor logs), not the training scale's 0.1 of them,
    and ``agents.load_sb3`` reads the algorithm from RL Zoo's run files."""
    work = tmp_path / "elsewhere"
    work.mkdir()
    train = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", TOX, "--gym-packages", "tissue_env",
             "--conf-file", "tissue_env.hyperparams.ppo", "-n", "128", "-f", str(tmp_path), "--eval-freq", "-1",
             "--seed", "0", "--hyperparams", "n_steps:32", "batch_size:32", "n_envs:2", "n_epochs:1"]
    r = subprocess.run(train, capture_output=True, text=True, timeout=600, cwd=work)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    run = tmp_path / "ppo" / "tissue_env-TherapyToxicity-v0_1"
    assert (run / "tissue_env-TherapyToxicity-v0.zip").exists()
    assert (run / "tissue_env-TherapyToxicity-v0" / "vecnormalize.pkl").exists()
    log = tmp_path / "enjoy_log"
    enjoy = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", TOX, "--gym-packages", "tissue_env",
             "-f", str(tmp_path), "--exp-id", "1", "-n", "160", "--no-render", "--deterministic",
             "--reward-log", str(log)]
    r = subprocess.run(enjoy, capture_output=True, text=True, timeout=600, cwd=work)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Loading running average" in r.stdout
    printed = [float(x) for x in re.findall(r"Episode Reward: (-?[0-9.]+)", r.stdout)]
    monitor = [float(line.split(",")[0]) for line in next(log.glob("*monitor.csv")).read_text().splitlines()[2:]]
    assert printed and monitor, r.stdout[-2000:]
    assert printed[0] == pytest.approx(monitor[0], abs=0.01)   # with the scale as env_wrapper: 0.1 x monitor
    # the package's own loader finds RL Zoo's statistics and its algorithm (args.yml) and applies them
    from agents import NormalizedObservations, load_sb3

    agent = load_sb3(run / "tissue_env-TherapyToxicity-v0.zip", env=TOX, trust_pickles=True)   # our own run
    assert isinstance(agent, NormalizedObservations)
