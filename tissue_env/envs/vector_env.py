"""``TherapyVectorEnv``: several therapy episodes in one process, stepped in
parallel threads.

The simulator's step loop is compiled with ``nogil=True``, so the tissues of
a batch advance at the same time on different cores without the pipes and
pickling of :class:`gymnasium.vector.AsyncVectorEnv`; only the thin Python
parts (validation, observation) take turns.  It is the ``vector_entry_point``
of every registered id: ``gymnasium.make_vec(id, num_envs)`` builds it by
default (``vectorization_mode="sync"`` / ``"async"`` still give Gymnasium's).
Same spaces, rewards and infos as :class:`TherapyEnv`; autoreset mode
NEXT_STEP (the step after an episode ends resets that env and returns reward
0, like Gymnasium's own vector envs); ``reset(seed=s)`` seeds env i with
``s + i`` (or a list of seeds), so env i reproduces ``TherapyEnv`` reset with
that seed.  Episodes time out at ``max_episode_steps`` (the registered
horizon) with ``truncated = True``.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from .config import TherapyConfig
from .therapy_env import TherapyEnv


class TherapyVectorEnv(VectorEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=2, config: TherapyConfig | None = None, preset="tissue_env/Therapy-v0",
                 render_mode=None, max_episode_steps=None, threads=None, **overrides):
        from .therapy_env import make_registered

        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid; allowed: an integer >= 1")
        if config is not None:
            self.envs = [TherapyEnv(config, render_mode=render_mode, **overrides) for _ in range(num_envs)]
        else:
            self.envs = [make_registered(preset, render_mode=render_mode, **overrides) for _ in range(num_envs)]
        if threads is None:
            threads = min(num_envs, os.cpu_count() or 1)
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads = {threads!r} is invalid; allowed: an integer >= 1")
        self.config = self.envs[0].config
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._threads = threads
        self._pool = ThreadPoolExecutor(threads - 1) if threads > 1 else None
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._obs = create_empty_array(self.single_observation_space, num_envs)

    def _map(self, fn, items):
        items = list(items)
        if self._pool is None or len(items) == 1:
            return [fn(x) for x in items]
        groups = [items[g::self._threads] for g in range(self._threads)]  # env i on thread i % threads
        futs = [self._pool.submit(lambda grp: [fn(x) for x in grp], grp) for grp in groups[1:]]
        mine = [fn(x) for x in groups[0]]  # the calling thread does a share instead of waiting idle
        per = [mine] + [f.result() for f in futs]
        return [per[i % self._threads][i // self._threads] for i in range(len(items))]

    def reset(self, *, seed=None, options=None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: {len(seeds)} seeds for {self.num_envs} envs; allowed: one per env")
        res = self._map(lambda i: self.envs[i].reset(seed=seeds[i], options=options), range(self.num_envs))
        infos = self._infos([info for _, info in res])
        self._autoreset[:] = False
        self._elapsed[:] = 0
        self._obs = concatenate(self.single_observation_space, [o for o, _ in res], self._obs)
        return self._copy_obs(), infos

    def _infos(self, infos):
        """Gymnasium's vector info layout (key -> array over envs, "_key" -> mask), built in one pass."""
        if any(set(i) != set(infos[0]) for i in infos):
            out = {}
            for k, info in enumerate(infos):
                out = self._add_info(out, info, k)
            return out
        out = {}
        mask = np.ones(self.num_envs, dtype=bool)
        for key, v in infos[0].items():
            vals = [i[key] for i in infos]
            if isinstance(v, dict):
                out[key] = self._infos(vals)
            elif isinstance(v, np.ndarray):
                out[key] = np.stack(vals)
            elif type(v) in (int, float, bool):
                out[key] = np.array(vals, dtype=type(v))
            else:
                arr = np.empty(self.num_envs, dtype=object)
                arr[:] = vals
                out[key] = arr
            out[f"_{key}"] = mask.copy()
        return out

    def _copy_obs(self):
        if isinstance(self._obs, dict):
            return {k: v.copy() for k, v in self._obs.items()}
        return self._obs.copy()

    def step(self, actions):
        acts = [actions[i] for i in range(self.num_envs)] if not isinstance(actions, dict) else None
        if acts is None:
            raise ValueError("actions: a dict is invalid; allowed: a batch with one action per env")
        # validate every action before any env moves
        doses = [None if self._autoreset[i] else self.envs[i].doses_from_action(acts[i]) for i in range(self.num_envs)]

        def one(i):
            env = self.envs[i]
            if self._autoreset[i]:
                obs, info = env.reset()
                return obs, 0.0, False, False, info
            reward, term, trunc, reason, err = env.core.step(doses[i])
            return env._obs(), reward, term, trunc, env.core.info(reason, err)

        res = self._map(one, range(self.num_envs))
        rewards = np.zeros(self.num_envs)
        terms = np.zeros(self.num_envs, dtype=bool)
        truncs = np.zeros(self.num_envs, dtype=bool)
        for i, (obs, r, te, tr, info) in enumerate(res):
            if self._autoreset[i]:
                self._elapsed[i] = 0
            else:
                self._elapsed[i] += 1
                if self.max_episode_steps is not None and self._elapsed[i] >= self.max_episode_steps:
                    tr = True
            rewards[i], terms[i], truncs[i] = r, te, tr
        infos = self._infos([x[4] for x in res])
        self._autoreset = terms | truncs
        self._obs = concatenate(self.single_observation_space, [x[0] for x in res], self._obs)
        return self._copy_obs(), rewards, terms, truncs, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for env in self.envs:
            env.close()


def make_vector(num_envs=2, preset="tissue_env/Therapy-v0", **kwargs):
    """The registered ids' vector entry point."""
    return TherapyVectorEnv(num_envs=num_envs, preset=preset, **kwargs)
