"""The dose grid of the offline track, and a wrapper that rounds any agent's doses onto it."""
from __future__ import annotations

import itertools

import numpy as np

from tissue_env._checks import invalid

from ..envs.codec import ActionCodec


def default_levels(k: int) -> int:
    """Levels per therapy: 11 for one therapy (steps of 0.1), 6 for two or three (steps of 0.2: 36 and 216
    dose vectors).

    :param k: the number of therapies.
    :returns: the levels per therapy.
    """
    return 11 if k == 1 else 6


class DoseGrid:
    """Every dose vector with ``levels`` levels per therapy in [0, 1], in
    ``itertools.product`` order (the first therapy varies slowest): index
    ``i`` is the dose vector ``doses[i]`` and the env action ``action(i)``.

    :param config: the env's TherapyConfig (its therapies and action codec).
    :param levels: levels per therapy (>= 2; default :func:`default_levels`).
    :raises ValueError: ``levels`` below 2.
    """

    def __init__(self, config, levels: int | None = None):
        self.k = len(config.therapies)
        n = default_levels(self.k) if levels is None else int(levels)
        if n < 2:
            raise invalid("levels", levels, "an integer >= 2")
        self.n_levels = n
        self.levels = np.linspace(0.0, 1.0, n)
        self.doses = np.array(list(itertools.product(self.levels, repeat=self.k)), dtype=np.float64)
        self.n = len(self.doses)
        self.codec = ActionCodec(config)

    def index(self, doses) -> int:
        """The grid index nearest to a dose vector (per therapy, the nearest level).

        :param doses: one dose per therapy (clipped to [0, 1]).
        :returns: the grid index.
        """
        d = np.clip(np.asarray(doses, np.float64).reshape(self.k), 0.0, 1.0)
        li = np.rint(d * (self.n_levels - 1)).astype(int)
        return int(np.ravel_multi_index(tuple(li), (self.n_levels,) * self.k))

    def indices(self, doses) -> np.ndarray:
        """The grid indices nearest to a batch of dose vectors (per therapy, the nearest level).

        :param doses: an (n, k) array (or anything reshaped to it), clipped to [0, 1].
        :returns: the (n,) int64 indices.
        """
        d = np.clip(np.asarray(doses, np.float64).reshape(-1, self.k), 0.0, 1.0)
        li = np.rint(d * (self.n_levels - 1)).astype(int)
        return np.ravel_multi_index(tuple(li.T), (self.n_levels,) * self.k).astype(np.int64)

    def action(self, i):
        """The env action of grid entry ``i``.

        :param i: a grid index.
        :returns: the action (the env's action codec of ``doses[i]``).
        """
        return self.codec.action(self.doses[int(i)])

    def noisy(self, doses, sigma: float) -> np.ndarray:
        """Probabilities over the grid of a clinician who means ``doses`` and
        prescribes each therapy's level with a discretised Gaussian error of
        standard deviation ``sigma`` (dose units), independently per therapy;
        ``sigma = 0``: the nearest level with probability 1.

        :param doses: the intended dose per therapy.
        :param sigma: the error's standard deviation (>= 0, finite).
        :returns: the (n,) probabilities over the grid.
        :raises ValueError: ``sigma`` negative or not finite.
        """
        d = np.clip(np.asarray(doses, np.float64).reshape(self.k), 0.0, 1.0)
        if sigma < 0 or not np.isfinite(sigma):
            raise invalid("sigma", sigma, "a finite number >= 0")
        p = np.ones(1)
        for j in range(self.k):
            if sigma == 0:
                q = np.zeros(self.n_levels)
                q[int(np.rint(d[j] * (self.n_levels - 1)))] = 1.0
            else:
                z = (self.levels - d[j]) / sigma
                q = np.exp(-0.5 * (z - z[np.argmin(np.abs(z))]) ** 2)   # shifted: no underflow to all zeros
                q /= q.sum()
            p = np.outer(p, q).reshape(-1)
        return p


class OnGrid:
    """Any agent with ``predict`` whose doses are rounded to the nearest grid
    level: the policy that importance sampling and FQE can score on data
    logged on the grid (``last_p``: the one-hot distribution of each batch entry).

    :param agent: any agent with SB3's ``predict``.
    :param config: the env's TherapyConfig.
    :param grid: the dose grid (default: :class:`DoseGrid` of ``config``).
    """

    def __init__(self, agent, config, grid: DoseGrid | None = None):
        self.agent = agent
        self.grid = grid or DoseGrid(config)
        self.observation_space = getattr(agent, "observation_space", None)
        self.action_space = getattr(agent, "action_space", None)
        self.name = f"{getattr(agent, 'name', type(agent).__name__)}@grid"
        self.last_p = None

    def reset(self):
        if hasattr(self.agent, "reset"):
            self.agent.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3's predict: the agent's action rounded to the nearest grid entry (``last_p``: its one-hot).

        :param observation: one observation or a batch.
        :param state: the agent's memory, passed to it.
        :param episode_start: passed to the agent.
        :param deterministic: passed to the agent.
        :returns: ``(action, state)``: the grid entry's env action(s) and the agent's memory.
        """
        a, state = self.agent.predict(observation, state, episode_start, deterministic)
        single = np.ndim(a) <= 1 and np.ndim(observation if not isinstance(observation, dict)
                                             else observation["vector"]) == 1
        acts = np.asarray(a).reshape(-1, np.asarray(a).shape[-1]) if np.ndim(a) else np.asarray(a).reshape(1, 1)
        idx = self.grid.indices(self.grid.codec.doses_batch(acts))
        self.last_p = np.eye(self.grid.n)[idx]
        out = np.array([self.grid.action(i) for i in idx])
        return (out[0] if single else out), state
