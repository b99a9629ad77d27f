"""Agents learned offline (``python -m studies.offline.train``): :func:`load_offline` reads
``models/offline/<task>/<learner>-<dataset>/`` (``final.json`` and ``policy.pt``) and returns an agent on
the package's one call, ``predict(obs, state=None, episode_start=None, deterministic=True)``."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tissue_env._checks import invalid

from .loading import ModelFileError

FINAL_KEYS = ("task_id", "learner", "behaviour", "dataset_id", "obs_mean", "obs_std", "obs_dim", "n_actions",
              "k", "grid_levels", "hidden")


class OfflineAgent:
    """A greedy policy of an offline learner: the argmax over the dose grid of
    the policy's logits (bc, iql) or Q-values (cql), or the actor's doses
    (td3bc), on standardised observations; batched like SB3's ``predict``.
    Memoryless (``state`` passes through).

    :param meta: the model's ``final.json`` (learner, behaviour, ``obs_mean``, ``obs_std``, grid levels).
    :param net: the torch network (:func:`tissue_env.offline.learners.policy_net`).
    :param config: the env's TherapyConfig (its dose grid must be the model's).
    :raises ModelFileError: the model's grid is not this env's.
    """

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
            raise ModelFileError(f"{meta.get('path', 'the model')}/final.json: its grid ({meta['n_actions']} actions, "
                             f"{meta['k']} therapies) is not this env's ({self.grid.n}, {self.grid.k})")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3's predict: the greedy dose of the grid (or the actor's) for one observation or a batch.

        :param observation: one observation, a batch, or a dict with ``"vector"``.
        :param state: passed through (no memory).
        :param episode_start: unused.
        :param deterministic: unused (the policy is greedy).
        :returns: ``(action, state)``.
        :raises ValueError: an observation with NaN or inf.
        """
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


MAX_HIDDEN = 4096   # hidden units per layer a model file may ask for (the studies train 128)
MAX_GRID = 101      # dose levels per therapy a model file may ask for (the studies use 6 or 11)


def _registered(task_id, where):
    """``task_id`` when it is an id this package registered (``tissue_env/...`` in Gymnasium's registry), else
    ModelFileError: ``gym.make("module:Id")`` imports ``module`` (from the working directory too), so an id
    read from a file is never given to ``gym.make`` unless it is one of ours."""
    from gymnasium.envs.registration import registry

    import tissue_env.envs  # noqa: F401  (registers the ids)

    ours = sorted(k for k in registry if k.startswith("tissue_env/"))
    if not isinstance(task_id, str) or ":" in task_id or task_id not in ours:
        raise invalid(f'{where}: task_id', task_id,
                      f"a registered id of tissue_env ({', '.join(ours)}); a 'module:Id' would import that module "
                      "and is never made (docs/trust.md)", width=100, error=ModelFileError)
    return task_id


def _int(meta, key, lo, hi, where):
    v = meta[key]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise invalid(f'{where}: {key}', v, f'an integer in [{lo}, {hi}]', width=80, error=ModelFileError)
    return v


def _stats(meta, dim, space, where):
    """obs_mean and obs_std as float32 arrays of shape (dim,): finite, the mean inside the observation space's
    bounds, the std > 0 and at most half the bounds' range (the most a variable inside them can spread; 1.0,
    which the learners write for a constant entry, is always allowed)."""
    low = np.asarray(getattr(space, "low", np.full(dim, -np.inf)), np.float64).reshape(-1)
    high = np.asarray(getattr(space, "high", np.full(dim, np.inf)), np.float64).reshape(-1)
    out = []
    for key in ("obs_mean", "obs_std"):
        v = meta[key]
        ok = isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok:
            raise invalid(f'{where}: {key}', v, f'a list of {dim} numbers', width=80, error=ModelFileError)
        a = np.asarray(v, np.float64)
        if a.shape != (dim,):
            raise ModelFileError(f"{where}: {key} has {a.size} entries; allowed: {dim} (obs_dim, the env's "
                                 f"observation size)")
        if key == "obs_mean":
            bad = ~np.isfinite(a) | (a < low) | (a > high)
            rule = "a finite number inside the observation space's bounds"
        else:
            cap = np.maximum((high - low) / 2.0, 1.0)
            bad = ~np.isfinite(a) | (a <= 0) | (a > cap)
            rule = "a finite number > 0, at most half the observation space's range (or 1)"
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise invalid(f'{where}: {key}[{j}]', a[j],
                          f'{rule} ([{low[j]:g}, {high[j]:g}] for entry {j})', error=ModelFileError)
        out.append(a.astype(np.float32))
    return out


def _weights(net, pt, learner, fj):
    """Load ``pt`` into ``net``: ``torch.load(weights_only=True)`` (no code runs), then every tensor checked
    (the names and shapes of the policy, floating point, finite) before it is copied in."""
    import torch

    try:
        sd = torch.load(pt, weights_only=True, map_location="cpu")
    except Exception as e:   # truncated (EOFError, RuntimeError), not torch's (UnpicklingError), code (refused)
        raise ModelFileError(f"{pt}: cannot be read as the {learner} policy's weights ({type(e).__name__}: "
                             f"{str(e)[:200]}); allowed: a state dict saved by torch.save") from None
    want = net.state_dict()
    if not isinstance(sd, dict) or set(sd) != set(want):
        got = sorted(sd)[:8] if isinstance(sd, dict) else type(sd).__name__
        raise ModelFileError(f"{pt}: holds {got}; allowed: the tensors {sorted(want)} of the {learner} policy "
                             f"that {fj} describes")
    for k, w in want.items():
        t = sd[k]
        if not isinstance(t, torch.Tensor) or not t.is_floating_point() or tuple(t.shape) != tuple(w.shape):
            what = (f"a {t.dtype} tensor of shape {tuple(t.shape)}" if isinstance(t, torch.Tensor)
                    else type(t).__name__)
            raise ModelFileError(f"{pt}: {k} is {what}; allowed: a floating-point tensor of shape "
                                 f"{tuple(w.shape)} (the {learner} policy that {fj} describes)")
        if not bool(torch.isfinite(t).all()):
            raise ModelFileError(f"{pt}: {k} holds NaN or inf; allowed: finite weights")
    net.load_state_dict(sd)


def _read_final(fj):
    """A model folder's ``final.json``, every field checked (see :func:`load_offline`).

    :param fj: the path of ``final.json``.
    :returns: ``(meta, task id, obs_dim)``.
    :raises ModelFileError: naming the file, the field and what is allowed.
    """
    from tissue_env.offline.learners import LEARNERS

    try:
        meta = json.loads(fj.read_text())
    except (OSError, ValueError) as e:
        raise ModelFileError(f"{fj}: cannot read it ({type(e).__name__}: {str(e)[:200]}); allowed: a folder "
                             f"written by -m studies.offline.train") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{fj}: holds a JSON {type(meta).__name__}; allowed: an object with {list(FINAL_KEYS)}")
    missing = [k for k in FINAL_KEYS if k not in meta]
    if missing:
        raise ModelFileError(f"{fj}: missing {missing}")
    task = _registered(meta["task_id"], fj)
    if meta["learner"] not in LEARNERS:
        raise invalid(f'{fj}: learner', meta['learner'], f'{list(LEARNERS)}', width=80, error=ModelFileError)
    for k in ("behaviour", "dataset_id"):
        if not isinstance(meta[k], str):
            raise invalid(f'{fj}: {k}', meta[k], 'a string', width=80, error=ModelFileError)
    dim = _int(meta, "obs_dim", 1, 100_000, fj)
    _int(meta, "hidden", 1, MAX_HIDDEN, fj)
    _int(meta, "k", 1, 16, fj)
    _int(meta, "grid_levels", 2, MAX_GRID, fj)
    _int(meta, "n_actions", 1, MAX_GRID ** 3, fj)
    return meta, task, dim


def load_offline(path, env=None):
    """The agent saved at ``path`` by ``python -m studies.offline.train`` (a folder with ``final.json`` and
    ``policy.pt``).

    Trust (docs/trust.md): the folder may come from anyone.  ``final.json`` is read as JSON and every field
    is checked; its ``task_id`` must be an id this package registered (a ``module:Id`` would make Gymnasium
    import that module, so it is refused, never made); ``policy.pt`` is read with
    ``torch.load(weights_only=True)``, which runs no code, and every tensor is checked.  Nothing in the folder
    runs code.

    :param path: the model folder.
    :param env: an env, or a registered id, whose spaces the agent must act on (default: the model's task,
        ``gym.make(task_id)``).
    :returns: an :class:`OfflineAgent` with ``observation_space`` and ``action_space`` set.
    :raises ModelFileError: (a ValueError) a file is missing, unreadable or malformed, its ``task_id`` is not
        one of this package's ids, ``obs_mean``/``obs_std`` are not ``obs_dim`` finite numbers inside the
        observation bounds (std > 0), or the weights are not the policy's finite floating-point tensors; the
        message names the file, the field and what is allowed.
    :raises ValueError: the model is of another task, or of other spaces, than ``env``.
    """
    import gymnasium as gym

    from tissue_env.offline.learners import build, policy_net

    path = Path(path)
    fj = path / "final.json"
    meta, task, dim = _read_final(fj)
    if env is None:
        env = gym.make(task)
    elif isinstance(env, str):
        env = gym.make(env)
    cfg = env.unwrapped.config
    spec_id = getattr(getattr(env, "spec", None), "id", None) or getattr(getattr(env.unwrapped, "spec", None),
                                                                         "id", None)
    if spec_id is not None and spec_id != task:
        raise ValueError(f"{path}: a model of {task}; the env is {spec_id}")
    shape = getattr(env.observation_space, "shape", None)
    if shape != (dim,):
        raise ModelFileError(f"{fj}: obs_dim = {dim}: the model reads observations of shape ({dim},); the env "
                             f"gives {env.observation_space}")
    mean, std = _stats(meta, dim, env.observation_space, fj)
    nets = build(meta["learner"], dim, meta["n_actions"], meta["k"], meta["hidden"])
    net = policy_net(meta["learner"], nets)
    _weights(net, path / "policy.pt", meta["learner"], fj)
    meta = dict(meta, path=str(path), obs_mean=mean, obs_std=std)
    agent = OfflineAgent(meta, net, cfg)
    agent.observation_space, agent.action_space = env.observation_space, env.action_space
    return agent
