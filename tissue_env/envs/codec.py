"""The one path between an action and the doses it stands for.

:class:`ActionCodec` gives the action space of a configuration, turns
actions into doses in [0, 1] (validated: one action or a batch, with the
same values bit for bit) and doses back into actions (for scripted agents).

- ``"box"``: ``Box(0, 1, (k,), float32)``, the doses;
- ``"symmetric"``: ``Box(-1, 1, (k,), float32)``, dose = (a + 1) / 2 (what
  SB3 recommends);
- ``"discrete"``: ``Discrete(dose_levels ** k)``, action i -> doses from its
  base-``dose_levels`` digits (therapy j is digit j), level l -> l / (levels - 1).

Overshoots: an action outside its box by at most ``ACTION_TOL`` of the box's
width (1 %: 0.01 for ``Box(0, 1)``, 0.02 for ``Box(-1, 1)``, i.e. 0.01 of a
dose either way) is clipped to the box; further out, NaN or inf raises
``ValueError`` naming the element, its therapy, the value and the allowed
range.  Why 1 %: learners' outputs overshoot by float rounding, by squashing
and rescaling (d3rlpy's evaluator sent -0.0036) or by a Gaussian's tail cut
late; 0.01 of a dose is below every dose grid the package uses (the finest,
ToxicityAware's, is 0.05) and the reward is the clipped dose's, so clipping
it changes nothing a learner can exploit; a policy acting on the wrong
range (a [-1, 1] policy on a [0, 1] box, as SuperSuit's action padding
makes) overshoots by up to 1 and is refused.

Accepted besides arrays of the right shape: lists and tuples, Python and
numpy numbers, integers too large for int64 (taken as floats, then
range-checked), masked arrays with nothing masked.  Refused with the
reason: wrong shape, a ragged batch, masked elements, complex numbers,
booleans, strings, ``None`` and mappings.  A discrete action is any one
integer-valued number: ``4``, ``np.int64(4)``, ``4.0``, ``[4]``,
``np.array([[4]])``; a discrete batch is one such action per env.
"""
from __future__ import annotations

import math
import numbers

import numpy as np
from gymnasium import spaces

from tissue_env._checks import invalid

ACTION_TOL = 0.01  # of the box's width: how far an action may overshoot its box and still be clipped into it


def tolerance(lo, hi):
    """How far outside ``[lo, hi]`` an action is clipped instead of refused."""
    return ACTION_TOL * (hi - lo)


def _plain(v):
    """A message-friendly form of a value (nan, not np.float64(nan); a huge integer shortened)."""
    v = v.item() if isinstance(v, np.generic) else v
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10 ** 20:
        return _Raw(f"{'-' if v < 0 else ''}~10**{len(str(abs(v))) - 1}")
    return v


def _scalar(x):
    """A single number (or 0-d array), told apart without numpy (np.ndim raises on a ragged list)."""
    return isinstance(x, (numbers.Number, np.generic)) or (isinstance(x, np.ndarray) and x.ndim == 0)


class _Raw(str):
    def __repr__(self):
        return str(self)


def _real(x):
    """A Python or numpy real number (not a bool) as a float (an integer beyond float range: +-inf), else None."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (numbers.Real, np.integer, np.floating)):
        return None
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _unmask(action, where, what="action"):
    """A masked array's data when nothing is masked; masked elements are refused (their data is not an action)."""
    if action is np.ma.masked:
        raise ValueError(f"{where}{what} is numpy's masked constant; allowed: a number (fill the mask first)")
    if np.ma.isMaskedArray(action):
        m = np.ma.getmaskarray(action)
        if m.any():
            raise ValueError(f"{where}{what} is a masked array with masked element(s) at {np.argwhere(m).tolist()}; "
                             f"allowed: plain numbers (fill the mask, e.g. a.filled(...), or drop it)")
        return np.ma.getdata(action)
    return action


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
        self.tol = tolerance(self.lo, self.hi)

    # ------------------------------------------------------------ decoding
    def _array(self, action, where):
        if isinstance(action, (dict, str, bytes)) or action is None:
            raise invalid(f"{where}action", action, f"{self.allowed()}")
        action = _unmask(action, where)
        try:
            a = np.asarray(action)
        except ValueError:  # ragged: numpy's message names no field
            raise ValueError(f"{where}action = {action!r} is ragged (rows of different lengths); allowed: "
                             f"{self.allowed()}") from None
        if a.dtype == object:  # e.g. a Python int beyond int64: each element taken as a float if it is a real number
            vals = [_real(x) for x in a.ravel().tolist()]
            if all(v is not None for v in vals):
                return np.array(vals, dtype=np.float64).reshape(a.shape)
        if a.dtype.kind not in "iuf":
            kind = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}.get(a.dtype.kind, "")
            raise invalid(f'{where}action', action,
                          self.allowed(), why=f"dtype {a.dtype}{(': ' + kind if kind else '')}")
        return a

    def allowed(self):
        if self.mode == "discrete":
            return f"an integer in [0, {self.space.n - 1}]"
        return (f"{self.k} real numbers in [{self.lo:g}, {self.hi:g}], one per therapy {self.names} (overshoots up "
                f"to {self.tol:g} are clipped)")

    def doses(self, action, where=""):
        """One action -> doses (k,) float64; ``where`` prefixes a message."""
        if self.mode == "discrete":
            return self._discrete(action, where)
        a = self._array(action, where).astype(np.float64)
        if a.shape != (self.k,):
            raise ValueError(f"{where}action has shape {a.shape}, which is invalid; allowed: ({self.k},), one dose "
                             f"per therapy {self.names}")
        self._check_range(a, where)
        a = np.clip(a, self.lo, self.hi)
        return (a + 1.0) / 2.0 if self.lo < 0 else a

    def doses_batch(self, actions):
        """A batch (n, k) -> doses (n, k), checked at once; a bad row raises
        the single-action message prefixed by ``actions[i] (env i): ``."""
        if isinstance(actions, (dict, str, bytes)) or actions is None:
            raise invalid("actions", actions, "a batch with one action per env")
        actions = _unmask(actions, "", "actions")
        if self.mode == "discrete":
            if _scalar(actions):  # iterating a number: "'int' object is not iterable"
                raise ValueError(f"actions = {_plain(actions)!r} is one action; allowed: a batch with one action per "
                                 f"env (e.g. [{_plain(actions)!r}] for one env), each {self.allowed()}")
            return np.array([self._discrete(a, f"actions[{i}] (env {i}): ") for i, a in enumerate(actions)])
        try:
            a = np.asarray(actions)
        except ValueError:  # ragged: each row checked alone, so the message names the row at fault
            a = None
        if a is None or a.dtype.kind not in "iuf":
            if _scalar(actions):
                raise invalid('actions', actions, f'(n_envs, {self.k}), one row of doses per env')
            rows = [self.doses(row, f"actions[{i}] (env {i}): ") for i, row in enumerate(actions)]
            if a is None:
                raise ValueError(f"actions are ragged (rows of different lengths); allowed: (n_envs, {self.k}), one "
                                 f"row of doses per env")
            return np.array(rows)  # e.g. rows with integers beyond int64, each checked as a single action
        a = a.astype(np.float64)
        if a.ndim != 2 or a.shape[1] != self.k:
            raise ValueError(f"actions have shape {a.shape}; allowed: (n_envs, {self.k}), one row of doses per env")
        bad = ~np.isfinite(a) | (a < self.lo - self.tol) | (a > self.hi + self.tol)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            self._check_range(a[i], f"actions[{i}] (env {i}): ")
        a = np.clip(a, self.lo, self.hi)
        return (a + 1.0) / 2.0 if self.lo < 0 else a

    def _check_range(self, a, where):
        for j, v in enumerate(a.tolist()):  # plain floats: the message says nan, not np.float64(nan)
            if not math.isfinite(v) or v < self.lo - self.tol or v > self.hi + self.tol:
                what = "not a finite number" if not math.isfinite(v) else "out of range"
                raise ValueError(f"{where}action[{j}] (therapy {self.names[j]!r}) = {v!r} is invalid ({what}); "
                                 f"allowed: [{self.lo:g}, {self.hi:g}] (overshoots up to {self.tol:g} are clipped)")

    def _discrete(self, action, where):
        """One integer-valued number, alone or as the one element of a list or array (``4``, ``4.0``, ``[4]``,
        ``np.array([[4]])``); booleans, fractions, NaN and several elements are refused."""
        n = self.space.n
        allowed = f"allowed: an integer in [0, {n - 1}]"
        if isinstance(action, (dict, str, bytes)) or action is None:
            raise ValueError(f"{where}action = {action!r} is invalid; {allowed}")
        action = _unmask(action, where)
        x = action
        if isinstance(action, (list, tuple, np.ndarray)):
            try:
                arr = np.asarray(action, dtype=object)
            except ValueError:
                arr = None
            if arr is None or arr.size != 1:
                size = "a ragged sequence" if arr is None else f"{arr.size} elements"
                raise ValueError(f"{where}action = {_plain(action)!r} ({size}) is invalid; {allowed} (one action)")
            x = arr.reshape(-1)[0]
        v = _real(x)
        if v is None or not math.isfinite(v) or v != math.floor(v):
            why = "not a number" if v is None else "not an integer"
            raise ValueError(f"{where}action = {_plain(action)!r} ({why}) is invalid; {allowed}")
        i = int(x) if isinstance(x, (numbers.Integral, np.integer)) else int(v)
        if not 0 <= i < n:
            raise ValueError(f"{where}action = {_plain(x)!r} is invalid (out of range); {allowed}")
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
