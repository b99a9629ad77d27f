"""Evaluation through the native vector env: several episodes at a time, one batched ``predict`` per step."""
from __future__ import annotations

import numpy as np

from .episodes import _agent, _describe, _failed, _keep, _record


def evaluate_vector(factory, task, seeds, overrides=None, n_envs=8, workers=None):
    """:func:`~tissue_env.evaluation.evaluate` through the native vector env: ``n_envs`` episodes at a time,
    one batched ``predict`` per step for all of them (recurrent states and ``episode_start`` per env, as SB3
    passes them), each env taking the next seed when its episode ends.  Every episode is the one
    :func:`~tissue_env.evaluation.run_episode` gives for its seed (a deterministic agent, the same returns;
    tests/test_bench.py).

    :param factory: an agent (anything with SB3's ``predict``), or ``factory(config)`` that builds one.
    :param task: a registered id or a :class:`~tissue_env.envs.TherapyConfig`.
    :param seeds: the episodes' seeds.
    :param overrides: TherapyConfig fields to override, or None.
    :param n_envs: the episodes in flight at once (at most one per seed).
    :param workers: the vector env's lanes (None: its default).
    :returns: the records, in the order of ``seeds``.
    :raises EvaluationError: when an episode or a lane fails, with the records of the finished episodes.
    """
    from ..envs.vector_env import TherapyVectorEnv

    seeds = [int(s) for s in seeds]
    if not seeds:  # as the serial path: no episodes, no records (and no vector env started)
        return []
    n = max(1, min(n_envs, len(seeds)))
    kw = dict(overrides or {})
    if isinstance(task, str):
        venv = TherapyVectorEnv(n, preset=task, workers=workers, **kw)
    else:
        venv = TherapyVectorEnv(n, config=task, workers=workers, **kw)
    batch = None
    try:
        agent = _agent(factory, venv.config)
        batch = _Episodes(venv, seeds)
        batch.reset()
        while batch.running():
            batch.step(agent)
    except Exception as e:   # one bad episode (or lane) must not discard the finished ones
        live = [s for s in (batch.seed_of if batch else []) if s is not None]
        done = [(batch.out if batch else {}).get(s) for s in seeds]
        raise _failed(f"a batched step failed with the episodes of seeds {live} in flight: {_describe(e)}", seeds,
                      done, seed=live[0] if len(live) == 1 else None, in_flight=live) from e
    except BaseException as e:
        _keep(e, seeds, [(batch.out if batch else {}).get(s) for s in seeds])
        raise
    finally:
        venv.close()
    return [batch.out[s] for s in seeds]


class _Episodes:
    """The episodes in flight on a vector env: the seed each env plays (None: idle), what each has gathered
    (return, steps, dose, peak toxicity), and the records of those that ended, by seed."""

    def __init__(self, venv, seeds):
        self.venv = venv
        self.n = n = venv.num_envs
        self.queue = list(reversed(seeds))
        self.out = {}
        self.seed_of = [self.queue.pop() if self.queue else None for _ in range(n)]
        self.acc = [[0.0, 0, 0.0, 0.0] for _ in range(n)]  # return, steps, dose, max toxicity
        self.start = np.ones(n, dtype=bool)
        self.state = None
        self.obs = [None] * n
        self.blank = None

    def reset(self):
        """Reset every env that has a seed (an env left without one steps on a stand-in observation)."""
        res = self.venv.run_each([None if s is None else ("reset", s) for s in self.seed_of])
        self.obs = [r[0] if r is not None else None for r in res]
        self.blank = next(o for o in self.obs if o is not None)

    def running(self):
        return any(s is not None for s in self.seed_of)

    def step(self, agent):
        """One batched ``predict`` and one step of every running env; an env whose episode ended records it
        and resets with the next seed."""
        venv = self.venv
        batch = venv.batch_obs([o if o is not None else self.blank for o in self.obs])
        actions, self.state = agent.predict(batch, self.state, self.start.copy(), deterministic=True)
        live = [s is not None for s in self.seed_of]
        doses = venv.doses(actions)
        res = venv.run_each([("step", d) if a else None for d, a in zip(doses, live)])
        self.start[:] = False
        cmds = [None] * self.n
        for i, r in enumerate(res):
            if r is not None:
                cmds[i] = self._gather(i, r)
        if any(c is not None for c in cmds):
            for i, r in enumerate(venv.run_each(cmds)):
                if r is not None:
                    self.obs[i] = r[0]

    def _gather(self, i, r):
        """Add env ``i``'s step ``r`` to its episode; at the episode's end, its record and the next seed's reset
        command (None when no seed is left, or the episode goes on)."""
        o, rew, term, trunc, info = r
        a = self.acc[i]
        a[0] += rew
        a[1] += 1
        a[2] += float(np.sum(info["doses"]))
        a[3] = max(a[3], float(info.get("toxicity", 0.0)))
        self.obs[i] = o
        if not (term or trunc):
            return None
        self.out[self.seed_of[i]] = _record(self.seed_of[i], a[0], a[1], a[2], a[3], info)
        self.acc[i] = [0.0, 0, 0.0, 0.0]
        self.seed_of[i] = self.queue.pop() if self.queue else None
        if self.seed_of[i] is None:
            return None
        self.start[i] = True
        return ("reset", self.seed_of[i])
