"""The joins with the clients RL users already run, each used as its own docs say: Gymnasium's checker without
matplotlib, torchrl's GymEnv, d3rlpy's Minari loader, and one scripted agent shared by two envs."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import tissue_env  # noqa: F401  (registers the ids)
from agents import reference_policy

RES = "tissue_env/TherapyResistance-v0"


def test_check_env_passes_on_every_id_without_matplotlib():
    """A plain install has no matplotlib: Gymnasium's check_env (which builds one env per listed render mode)
    must pass on every registered id, and render_mode='human' must say which extra it needs."""
    code = textwrap.dedent("""
        import sys
        sys.modules["matplotlib"] = None   # as if not installed: find_spec gives None, import fails
        import warnings
        import gymnasium as gym
        from gymnasium.utils.env_checker import check_env
        import tissue_env
        from tissue_env.envs import ENV_IDS
        for env_id in ENV_IDS:
            env = gym.make(env_id, n0=40, horizon=3, warmup=0)
            assert env.metadata["render_modes"] == ["rgb_array"], env.metadata
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                check_env(env.unwrapped)
            env.close()
        try:
            gym.make("tissue_env/Therapy-v0", render_mode="human")
        except ImportError as e:
            assert "plot" in str(e), e
        else:
            raise AssertionError("render_mode='human' without matplotlib was accepted")
        print("checked", len(ENV_IDS))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "checked" in r.stdout


def _episode_with(agent_for, seeds, interleave):
    envs = [gym.make(RES, fidelity="faster", horizon=20) for _ in seeds]
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    agents = agent_for(envs)
    total = [0.0] * len(envs)
    live = list(range(len(envs)))
    order = (lambda: list(live)) if interleave else (lambda: live[:1])
    while live:
        for i in order():
            a, _ = agents[i].predict(obs[i])
            obs[i], r, te, tr, _ = envs[i].step(a)
            total[i] += r
            if te or tr:
                live.remove(i)
    return total


def test_one_scripted_agent_shared_by_two_interleaved_envs_is_refused():
    """The everyday ``a, _ = agent.predict(obs)`` keeps one memory per batch entry: an agent with memory called
    from two envs in turn would mix them (issue: -120.2 against -94.6 run apart); it must refuse instead, and one
    agent per env (or the same agent on one env at a time) gives the episodes run apart."""
    env = gym.make(RES, fidelity="faster", horizon=20)
    shared = reference_policy(RES, env.unwrapped.config)
    with pytest.raises(ValueError, match="several envs"):
        _episode_with(lambda envs: [shared] * len(envs), [1, 2], interleave=True)
    apart = [_episode_with(lambda envs: [reference_policy(RES, envs[0].unwrapped.config)], [s], False)[0]
             for s in (1, 2)]
    own = _episode_with(lambda envs: [reference_policy(RES, e.unwrapped.config) for e in envs], [1, 2], True)
    assert own == apart
    shared.reset()
    batched = []   # the same agent with the state passed back: no refusal, same episodes
    envs = [gym.make(RES, fidelity="faster", horizon=20) for _ in (1, 2)]
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, (1, 2))]
    states, totals, done = [None, None], [0.0, 0.0], [False, False]
    while not all(done):
        for i in (0, 1):
            if done[i]:
                continue
            a, states[i] = shared.predict(obs[i], state=states[i])
            obs[i], r, te, tr, _ = envs[i].step(a)
            totals[i] += r
            done[i] = te or tr
    batched = totals
    assert batched == apart


def test_torchrl_gymenv_builds_every_task_id():
    """torchrl's ``GymEnv(id)`` passes ``frameskip`` and drops it only when the TypeError reads like Python's own
    'unexpected keyword argument'; every task id must build and roll out."""
    import torch
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    from tissue_env.envs import TASK_CARDS

    torch.manual_seed(0)   # torchrl's random actions
    for card in TASK_CARDS.values():
        env = GymEnv(f"tissue_env/{card.id}", n0=40, horizon=4, warmup=0)
        env.set_seed(0)
        td = env.rollout(3, break_when_any_done=False)   # a random dose may end an episode early: it resets
        assert td["next", "reward"].shape == (3, 1) and np.isfinite(td["next", "reward"].numpy()).all()
        env.close()
    env = GymEnv("tissue_env/TherapyEasy-v0")
    check_env_specs(env)
    env.close()


def test_d3rlpy_loads_a_dataset_with_get_minari_and_learns_from_it(tmp_path, monkeypatch):
    """``d3rlpy.datasets.get_minari(<dataset id>)`` as d3rlpy's docs show it: the dataset's env spec records an
    integer ``max_episode_steps`` (the task's horizon in control steps), and a d3rlpy learner fits on it."""
    import d3rlpy

    from studies.offline.datasets import clinic
    from tissue_env.offline import data

    eps = data.generate("toxicity", clinic("toxicity", "reference-low"), episodes=2, workers=1, progress=False)
    data.write_dataset(eps, "toxicity", "reference-low", tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset, env = d3rlpy.datasets.get_minari(data.dataset_id("toxicity", "reference-low"))
    cfg = env.unwrapped.config
    assert env.spec.max_episode_steps == data.episode_steps(cfg) == 150
    assert dataset.transition_count == sum(len(e["rewards"]) for e in eps)
    bc = d3rlpy.algos.BCConfig(batch_size=16).create(device="cpu:0")
    bc.fit(dataset, n_steps=20, n_steps_per_epoch=20, show_progress=False, save_interval=10**6,
           experiment_name="bc", logger_adapter=d3rlpy.logging.NoopAdapterFactory())
    a = bc.predict(np.asarray(eps[0]["observations"][:1], np.float32))
    assert a.shape == (1, *env.action_space.shape) and np.isfinite(a).all()


def test_supersuit_to_sb3_with_the_public_workarounds():
    """SuperSuit's pipeline into SB3 as docs/envs.md shows it: ``PPO(..., seed=0)`` learns (SuperSuit alone raises
    in ``seed()``), and a horizon end reaches SB3 marked as a truncation (SuperSuit alone folds it into done)."""
    import supersuit as ss
    from stable_baselines3 import PPO

    from tissue_env.envs import preset
    from tissue_env.training.multiagent import IndicatedParallelEnv, sb3_vec_env

    cfg = preset(action="symmetric", n0=40, horizon=3, warmup=0)
    bare = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(IndicatedParallelEnv(cfg)), 1, num_cpus=0,
                                 base_class="stable_baselines3")
    with pytest.raises(AttributeError):   # SuperSuit's bug, which the wrapper works around
        PPO("MlpPolicy", bare, seed=0, n_steps=8, batch_size=8, device="cpu")
    venv = sb3_vec_env(IndicatedParallelEnv(cfg), n_envs=2)
    model = PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=8, n_epochs=1, device="cpu")
    model.learn(16)
    venv.reset()
    for _ in range(3):
        *_, dones, infos = venv.step(np.zeros((venv.num_envs, 1), np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)   # the horizon: truncated, bootstrapped
    with pytest.raises(ValueError, match="n_envs = 0 is invalid"):
        sb3_vec_env(IndicatedParallelEnv(cfg), n_envs=0)
