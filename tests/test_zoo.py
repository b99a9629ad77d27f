"""The benchmark's training runs (tissue_env.studies.zoo): what a run saves is what the leaderboard loads."""
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import NormalizedObservations, load_sb3  # noqa: E402
from tissue_env.envs import env_id  # noqa: E402
from tissue_env.studies import zoo  # noqa: E402


def test_a_normalized_run_saves_its_statistics_and_the_loaded_agent_applies_them(tmp_path, monkeypatch):
    monkeypatch.setattr(zoo, "CURVE_SEEDS", 2)
    monkeypatch.setattr(zoo, "CURVE_POINTS", 1)
    monkeypatch.setattr(zoo, "HYPER", {**zoo.HYPER, "PPO": dict(zoo.HYPER["PPO"], n_steps=32, batch_size=64,
                                                                    n_epochs=1)})
    zoo.train_one({"task": "toxicity", "algo": "PPO-norm", "label": "PPO-norm", "timesteps": 256,
                   "out": str(tmp_path)}, 0)
    d = tmp_path / "toxicity" / "PPO-norm_s0"
    meta = json.loads((d / "final.json").read_text())
    tid = env_id("toxicity")
    import gymnasium as gym

    env = gym.make(tid)
    dim = env.observation_space.shape[0]
    st = meta["obs_norm"]
    assert len(st["mean"]) == dim and len(st["var"]) == dim
    assert np.all(np.asarray(st["var"]) > 0) and np.any(np.abs(np.asarray(st["mean"])) > 1e-3)
    assert len(meta["curve"]) == 1 and np.isfinite(meta["curve"][0]["mean"])
    assert not list(d.glob("checkpoints/*"))

    agent = load_sb3(d / "final.zip", env=tid)
    assert isinstance(agent, NormalizedObservations)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    mine, _ = agent.predict(obs, deterministic=True)
    z = np.clip((obs - np.asarray(st["mean"])) / np.sqrt(np.asarray(st["var"]) + st["epsilon"]), -st["clip_obs"],
                st["clip_obs"]).astype(np.float32)
    theirs, _ = agent.model.predict(z, deterministic=True)
    np.testing.assert_array_equal(mine, theirs)

    with pytest.raises(ValueError, match="obs_norm"):
        NormalizedObservations(agent.model, mean=st["mean"][:-1], var=st["var"][:-1])


def test_the_default_plan_trains_exactly_the_models_the_leaderboard_shows():
    """``benchmark_therapies.py --train`` regenerates the leaderboard from one command: its training plan must
    be every model in models/zoo (each with its final.json), no more and no fewer."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "models" / "zoo"
    have = set()
    for meta in root.glob("*/*/final.json"):
        m = json.loads(meta.read_text())
        have.add(f"{m['task']}-{m.get('label', m['algo'])}-s{m['seed']}")
    assert len(have) >= 40
    planned = {r.key for r in zoo.plan(list(zoo.TASKS), zoo.DEFAULT_ALGOS.split(","), [0, 1, 2], 1.0, root)}
    assert planned == have
