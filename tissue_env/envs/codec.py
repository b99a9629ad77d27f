"""The one path between an action and the doses it stands for.

:class:`ActionCodec` gives the action space of a configuration, turns
actions into doses in [0, 1] (validated: one action or a batch, with the
same values bit for bit) and doses back into actions (for scripted agents).

- ``"box"``: ``Box(0, 1, (k,), float32)``, the doses;
- ``"symmetric"``: ``Box(-1, 1, (k,), float32)``, dose = (a + 1) / 2 (what
  SB3 recommends);
- ``"discrete"``: ``Discrete(dose_levels ** k)``, action i -> doses from its
  base-``dose_levels`` digits (therapy j is digit j), level l -> l / (levels - 1).

An action outside its space by more than ``ACTION_TOL`` (float32 rounding),
with a NaN, of the wrong shape or of a non-numeric type raises
``ValueError`` naming the element, its therapy and the allowed range;
within the tolerance it is clipped.  Complex numbers, booleans, strings,
``None`` and mappings are refused.
"""
from __future__ import annotations

import math
import numbers

import numpy as np
from gymnasium import spaces

ACTION_TOL = 1e-6


def _plain(v):
    """A message-friendly form of a value (nan, not np.float64(nan))."""
    return v.item() if isinstance(v, np.generic) else v


class ActionCodec:
    def __init__(self, cfg):
        self.k = len(cfg.therapies)
        self.names = [t.name for t in cfg.therapies]
        self.mode = cfg.action
        self.levels = cfg.dose_levels
        if cfg.action == "box":
            self.space = spaces.Box(0.0, 1.0, (self.k,), np.float32)
        elif cfg.action == "symmetric":
            self.space = spaces.Box(-1.0, 1.0, (self.k,), np.float32)
        else:
            self.space = spaces.Discrete(self.levels ** self.k)
        self.lo, self.hi = (-1.0, 1.0) if cfg.action == "symmetric" else (0.0, 1.0)

    # ------------------------------------------------------------ decoding
    def _array(self, action, where):
        if isinstance(action, (dict, str, bytes)) or action is None:
            raise ValueError(f"{where}action = {action!r} is invalid; allowed: {self.allowed()}")
        a = np.asarray(action)
        if a.dtype.kind not in "iuf" or a.dtype == object:
            raise ValueError(f"{where}action = {action!r} (dtype {a.dtype}) is invalid; allowed: {self.allowed()}")
        return a

    def allowed(self):
        if self.mode == "discrete":
            return f"an integer in [0, {self.space.n - 1}]"
        return f"{self.k} real numbers in [{self.lo:g}, {self.hi:g}], one per therapy {self.names}"

    def doses(self, action, where=""):
        """One action -> doses (k,) float64; ``where`` prefixes a message."""
        if self.mode == "discrete":
            return self._discrete(action, where)
        a = self._array(action, where).astype(np.float64)
        if a.shape != (self.k,):
            raise ValueError(f"{where}action has shape {a.shape}; allowed: ({self.k},), one dose per therapy "
                             f"{self.names}")
        self._check_range(a, where)
        a = np.clip(a, self.lo, self.hi)
        return (a + 1.0) / 2.0 if self.lo < 0 else a

    def doses_batch(self, actions):
        """A batch (n, k) -> doses (n, k), checked at once; a bad row raises
        the single-action message prefixed by ``actions[i] (env i): ``."""
        if self.mode == "discrete":
            if isinstance(actions, (dict, str, bytes)) or actions is None:
                raise ValueError(f"actions = {actions!r} is invalid; allowed: one action per env")
            return np.array([self._discrete(a, f"actions[{i}] (env {i}): ") for i, a in enumerate(actions)])
        if isinstance(actions, (dict, str, bytes)) or actions is None:
            raise ValueError(f"actions = {actions!r} is invalid; allowed: a batch with one row of doses per env")
        a = np.asarray(actions)
        if a.dtype.kind not in "iuf":
            for i, row in enumerate(actions):
                self.doses(row, f"actions[{i}] (env {i}): ")
            raise ValueError(f"actions (dtype {a.dtype}) are invalid; allowed: real numbers")
        a = a.astype(np.float64)
        if a.ndim != 2 or a.shape[1] != self.k:
            raise ValueError(f"actions have shape {a.shape}; allowed: (n_envs, {self.k}), one row of doses per env")
        bad = ~np.isfinite(a) | (a < self.lo - ACTION_TOL) | (a > self.hi + ACTION_TOL)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            self._check_range(a[i], f"actions[{i}] (env {i}): ")
        a = np.clip(a, self.lo, self.hi)
        return (a + 1.0) / 2.0 if self.lo < 0 else a

    def _check_range(self, a, where):
        for j, v in enumerate(a.tolist()):  # plain floats: the message says nan, not np.float64(nan)
            if not math.isfinite(v) or v < self.lo - ACTION_TOL or v > self.hi + ACTION_TOL:
                raise ValueError(f"{where}action[{j}] (therapy {self.names[j]!r}) = {v!r} is invalid; allowed: "
                                 f"[{self.lo:g}, {self.hi:g}]")

    def _discrete(self, action, where):
        n = self.space.n
        if isinstance(action, (bool, np.bool_)) or not (
                isinstance(action, (numbers.Integral, np.integer)) or
                (isinstance(action, np.ndarray) and action.size == 1 and action.dtype.kind in "iu")):
            if isinstance(action, (float, np.floating)) and math.isfinite(action) and action == round(action):
                action = int(action)
            elif isinstance(action, np.ndarray) and action.size == 1 and action.dtype.kind == "f" and \
                    np.isfinite(action).all() and float(action.reshape(())) == round(float(action.reshape(()))):
                action = int(action.reshape(()))
            else:
                raise ValueError(f"{where}action = {_plain(action)!r} is invalid; allowed: an integer in [0, {n - 1}]")
        i = int(np.asarray(action).reshape(()))
        if not 0 <= i < n:
            raise ValueError(f"{where}action = {i} is invalid; allowed: an integer in [0, {n - 1}]")
        lv = self.levels
        return np.array([(i // lv ** j) % lv for j in range(self.k)], dtype=np.float64) / (lv - 1)

    # ------------------------------------------------------------ encoding
    def action(self, doses):
        """Doses in [0, 1] (k,) -> an action of the space (the inverse of :meth:`doses`)."""
        d = np.clip(np.asarray(doses, dtype=np.float64), 0.0, 1.0)
        if self.mode == "box":
            return d.astype(np.float32)
        if self.mode == "symmetric":
            return (2.0 * d - 1.0).astype(np.float32)
        digits = np.rint(d * (self.levels - 1)).astype(int)
        return int(sum(int(x) * self.levels ** j for j, x in enumerate(digits)))

    def actions(self, doses):
        """A batch of doses (n, k) -> a batch of actions."""
        d = np.asarray(doses, dtype=np.float64)
        if self.mode == "discrete":
            return np.array([self.action(r) for r in d])
        return np.stack([self.action(r) for r in d]) if len(d) else np.zeros((0, self.k), np.float32)
