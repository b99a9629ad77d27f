"""Agents learned offline (``python -m studies.offline.train``): :func:`load_offline` reads
``models/offline/<task>/<learner>-<dataset>/`` (``final.json`` and ``policy.pt``) and returns an agent on
the package's one call, ``predict(obs, state=None, episode_start=None, deterministic=True)``."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FINAL_KEYS = ("task_id", "learner", "behaviour", "dataset_id", "obs_mean", "obs_std", "obs_dim", "n_actions",
              "k", "grid_levels", "hidden")


class OfflineAgent:
    """A greedy policy of an offline learner: the argmax over the dose grid of
    the policy's logits (bc, iql) or Q-values (cql), or the actor's doses
    (td3bc), on standardised observations; batched like SB3's ``predict``.
    Memoryless (``state`` passes through)."""

    def __init__(self, meta, net, config):
        from tissue_env.offline.grid import DoseGrid

        self.meta = meta
        self.name = f"{meta['learner']}-{meta['behaviour']}"
        self.learner = meta["learner"]
        self.net = net.eval()
        self.mean = np.asarray(meta["obs_mean"], np.float32)
        self.std = np.asarray(meta["obs_std"], np.float32)
        self.grid = DoseGrid(config, meta["grid_levels"])
        if self.grid.n != meta["n_actions"] or self.grid.k != meta["k"]:
            raise ValueError(f"{meta.get('path', 'the model')}: its grid ({meta['n_actions']} actions, "
                             f"{meta['k']} therapies) is not this env's ({self.grid.n}, {self.grid.k})")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        import torch

        if isinstance(observation, dict):
            observation = observation["vector"]
        obs = np.asarray(observation, np.float32)
        single = obs.ndim == 1
        x = obs.reshape(-1, len(self.mean))
        if not np.all(np.isfinite(x)):
            raise ValueError("observation contains NaN or inf")
        with torch.no_grad():
            y = self.net(torch.as_tensor((x - self.mean) / self.std)).numpy()
        if self.learner == "td3bc":
            acts = np.array([self.grid.codec.action(d) for d in np.clip(y, 0.0, 1.0)])
        else:
            acts = np.array([self.grid.action(i) for i in y.argmax(1)])
        return (acts[0] if single else acts), state


def load_offline(path, env=None):
    """The agent saved at ``path`` (a folder with ``final.json`` and ``policy.pt``).  ``env``: an env (or a
    task id) whose spaces the agent must act on: a model of another task, or another observation or
    action space, is refused with a ValueError naming both."""
    import gymnasium as gym
    import torch

    from tissue_env.offline.learners import build, policy_net

    from .loading import ModelFileError

    path = Path(path)
    try:
        meta = json.loads((path / "final.json").read_text())
    except (OSError, ValueError) as e:
        raise ModelFileError(f"{path / 'final.json'}: cannot read it ({e}); allowed: a folder written by "
                             f"-m studies.offline.train") from e
    missing = [k for k in FINAL_KEYS if k not in meta]
    if missing:
        raise ModelFileError(f"{path / 'final.json'}: missing {missing}")
    import tissue_env.envs  # noqa: F401  (registers the ids)

    if env is None:
        env = gym.make(meta["task_id"])
    elif isinstance(env, str):
        env = gym.make(env)
    cfg = env.unwrapped.config
    spec_id = getattr(getattr(env, "spec", None), "id", None) or getattr(getattr(env.unwrapped, "spec", None),
                                                                         "id", None)
    if spec_id is not None and spec_id != meta["task_id"]:
        raise ValueError(f"{path}: a model of {meta['task_id']}; the env is {spec_id}")
    nets = build(meta["learner"], meta["obs_dim"], meta["n_actions"], meta["k"], meta["hidden"])
    net = policy_net(meta["learner"], nets)
    try:
        net.load_state_dict(torch.load(path / "policy.pt", weights_only=True))
    except (OSError, RuntimeError, ValueError) as e:
        raise ModelFileError(f"{path / 'policy.pt'}: cannot load it into the {meta['learner']} policy ({e})") from e
    shape = getattr(env.observation_space, "shape", None)
    if shape != (meta["obs_dim"],):
        raise ValueError(f"{path}: the model reads observations of shape ({meta['obs_dim']},); the env gives "
                         f"{env.observation_space}")
    meta = dict(meta, path=str(path))
    agent = OfflineAgent(meta, net, cfg)
    agent.observation_space, agent.action_space = env.observation_space, env.action_space
    return agent
