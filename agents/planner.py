"""A planner that uses the simulator itself: model-predictive control over
copies of the live env (an upper reference for what a therapy can do).

At each control step :meth:`Planner.plan` copies the patient's full
simulator state (:func:`tissue_env.envs.copy_env`), rolls candidate dose
sequences of ``horizon`` control steps forward on ``futures`` copies each
(every copy reseeded: births, deaths, polarity noise and biopsies drawn
anew; the same ``futures`` seeds for every candidate of a decision, so
candidates are compared on common random numbers), scores a candidate by
its mean summed reward over its futures, and returns the first dose of the
best; the next step plans again, warm-started from the rest of that plan.

Search: ``method="cem"`` (cross-entropy method: ``iterations`` rounds of
``candidates`` sequences drawn from a Gaussian per (step, therapy) clipped
to [0, 1], refitted to the best ``elite_frac``) or ``"shooting"`` (random
shooting: ``candidates`` uniform sequences, one round).  One candidate of
the first round is the previous plan shifted by one step (its last dose
held), so a plan found once is kept until a better one is, and (with up to
3 therapies) the next ones are the constant plans at the corners of the
dose box (each therapy off or at full dose), so the bang-bang answers are
always among those scored (room allowing: one slot stays random).  Budget per
decision: ``horizon x candidates x futures x iterations`` simulated control
steps (:attr:`Planner.budget`).

It sees what no agent does: the whole simulator state (the patient's
parameters, every cell) and its dynamics, not the future's randomness (the
copies never take the live env's own noise stream).  It may plan at a
cheaper fidelity than the env it acts on (``fidelity="fast"``: the copies
step with the env's ``dt`` times the level's factor,
:data:`tissue_env.envs.config.FIDELITY`; the level is applied to the live
env's configuration, so plan on an env at "reference").

Its call is :meth:`Planner.act` ``(env) -> action`` on the live env (it
needs the state, not the observation), so it has no SB3 ``predict``:
:func:`tissue_env.evaluation.evaluate` builds its own envs and hands the
agent observations only; :meth:`Planner.episode` runs one episode and
returns the record ``evaluate`` gives per seed.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import time

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.config import FIDELITY
from tissue_env.envs.snapshot import copy_env

__all__ = ["Planner", "METHODS"]

METHODS = ("cem", "shooting")
_STD0 = 0.5       # CEM: the sampling spread of every round's first draw (doses live in [0, 1])
_STD_MIN = 0.05   # CEM: the spread never shrinks below this (keeps exploring within a decision)


def _int(name, v, lo):
    """An integer >= ``lo`` (:func:`tissue_env._checks.integer`)."""
    from tissue_env._checks import integer

    return integer(name, v, lo)


def _base(env):
    from tissue_env.envs.therapy_env import TherapyEnv

    base = getattr(env, "unwrapped", env)
    if not isinstance(base, TherapyEnv):
        raise invalid("env", env, "a TherapyEnv or a Gymnasium wrapper of one")
    return base


class Planner:
    """Model-predictive control on copies of the live env (see the module docstring).

    :param horizon: doses in each candidate sequence (>= 1); the plan looks ``horizon x hold`` control steps ahead.
    :param hold: control steps each dose of a plan is held (>= 1); the planner decides every ``hold`` steps (the
        first dose of the best plan is given for ``hold`` steps, then it plans again).
    :param candidates: dose sequences scored per round (>= 1; CEM needs >= 2).
    :param futures: stochastic futures (reseeded copies) per candidate (>= 1).
    :param iterations: CEM rounds per decision (>= 1; "shooting": exactly 1).
    :param method: "cem" or "shooting".
    :param elite_frac: CEM: the fraction of a round's candidates its Gaussian is refitted to, in (0, 1].
    :param fidelity: the level (:data:`~tissue_env.envs.config.FIDELITY`) the copies step at, applied to the
        live env's configuration ("reference": the env's own; "fast": twice its dt).
    :param seed: the planner's own randomness (candidate draws and the futures' seeds), an integer >= 0.
    :param tail: control steps every rollout goes on after its plan (>= 0; default 0), so that a plan is scored by
        where it leaves the patient too: with ``tail_policy`` None, the plan's last dose held; else that policy's.
    :param tail_policy: None, or a scripted agent (``predict``, e.g. ``agents.reference_policy(task, config)``)
        that doses the tail: a rollout planner on that base policy.  The policy itself, run from now, is one
        more candidate at every decision (followed for the block when it scores best), so the planner improves on
        it when the futures are enough.  Its memory follows the live episode (it sees every observation of it
        and of each rollout) and is copied into each rollout.
    :param switch_z: how sure the planner must be before it leaves ``tail_policy`` (>= 0; default 0): the best
        candidate replaces the base policy only when its advantage over it, paired future by future (common
        random numbers), exceeds ``switch_z`` standard errors (0: any advantage of the means, as before).  The
        best of many candidates judged on a few futures is the luckiest one (the optimiser's curse); a
        one-sided 95 % rule (``switch_z=1.645``) keeps the base policy unless the futures show it beaten.
    :raises ValueError: any parameter outside what is allowed (named, with its value), before anything is set.
    """

    def __init__(self, horizon=4, hold=5, candidates=16, futures=2, iterations=2, method="cem", elite_frac=0.25,
                 fidelity="fast", seed=0, tail=0, tail_policy=None, switch_z=0.0):
        horizon = _int("horizon", horizon, 1)
        hold = _int("hold", hold, 1)
        tail = _int("tail", tail, 0)
        if tail_policy is not None and not callable(getattr(tail_policy, "predict", None)):
            raise invalid('tail_policy', tail_policy,
                          "None or an agent with SB3's predict(obs, state, episode_start, deterministic) "
                          "built for the env's config")
        candidates = _int("candidates", candidates, 1)
        futures = _int("futures", futures, 1)
        iterations = _int("iterations", iterations, 1)
        seed = _int("seed", seed, 0)
        if method not in METHODS:
            raise invalid("method", method, f"{list(METHODS)}")
        if method == "cem" and candidates < 2:
            raise ValueError(f"candidates = {candidates!r} is invalid for method 'cem'; allowed: an integer >= 2 "
                             f"(its elites are refitted)")
        if method == "shooting" and iterations != 1:
            raise ValueError(f"iterations = {iterations!r} is invalid for method 'shooting'; allowed: 1 (draw more "
                             f"candidates instead)")
        if isinstance(elite_frac, (bool, np.bool_)) or not isinstance(elite_frac, (int, float, np.floating)) or \
                not (0 < elite_frac <= 1):
            raise invalid("elite_frac", elite_frac, "a number in (0, 1]")
        if fidelity not in FIDELITY:
            raise invalid("fidelity", fidelity, f"{list(FIDELITY)}")
        if isinstance(switch_z, (bool, np.bool_)) or not isinstance(switch_z, (int, float, np.floating)) or \
                not (math.isfinite(switch_z) and switch_z >= 0):
            raise invalid("switch_z", switch_z, "a finite number >= 0")
        self.horizon, self.hold, self.candidates, self.futures = horizon, hold, candidates, futures
        self.iterations, self.tail, self.tail_policy = iterations, tail, tail_policy
        self.method, self.elite_frac, self.fidelity, self.seed = method, float(elite_frac), fidelity, seed
        self.switch_z = float(switch_z)
        self.n_elite = max(1, int(math.ceil(self.elite_frac * candidates)))
        self._future_seeds = [int(np.random.SeedSequence([seed, 1, j]).generate_state(1)[0]) for j in
                              range(futures)]
        self._configs = {}   # live config -> planning config
        self.reset()

    @property
    def budget(self) -> int:
        """The planning budget, horizon x candidates x futures x iterations: without a tail, the simulated control
        steps per control step of the episode (a decision, every ``hold`` steps, simulates ``hold`` times as many;
        a tail adds ``tail x candidates x futures x iterations`` per decision)."""
        return self.horizon * self.candidates * self.futures * self.iterations

    def reset(self):
        """Forget the warm start and restart the planner's random stream (a new episode)."""
        self._rng = np.random.default_rng([self.seed, 0])
        # an episode is known by its tissue (reset builds a new one; a step never replaces it)
        self._warm = None      # (tissue, control step it is for, the previous plan shifted by one block)
        self._now = None       # (tissue, the control steps it is for, the doses being held)
        self._tail_seen = None  # (tissue, control step) the tail policy's memory was last brought to
        self._tail_state = None
        self._tail_before = None  # its memory before the current step's observation
        self._tail_action = None  # its action on the current step's observation
        self.last_score = None  # the mean return over its futures of the last plan chosen

    # ------------------------------------------------------------ planning
    def _plan_config(self, cfg):
        pc = self._configs.get(id(cfg))
        if pc is None or pc[0] is not cfg:
            # mid-episode only the step size matters (the level's relax / warm-up settings act at reset)
            f = FIDELITY[self.fidelity].get("dt_factor", 1.0)
            pc = self._configs[id(cfg)] = (cfg, dataclasses.replace(cfg, dt=cfg.dt * f) if f != 1.0 else cfg)
        return pc[1]

    def _rollouts(self, base, plan_cfg, seqs):
        """The return of each dose sequence (C, H, k) on each future, (F, C), on common random numbers; an entry
        None is the tail policy itself from now on (for ``horizon x hold + tail`` steps)."""
        scores = np.zeros((len(self._future_seeds), len(seqs)))
        for f, s in enumerate(self._future_seeds):
            for c, seq in enumerate(seqs):
                e = self._start(base, f, s)
                if plan_cfg is not base.config:
                    e.config = e.core.cfg = plan_cfg
                core, ret, end = e.core, 0.0, False
                # the tail policy reads each observation once, when it would act on it: the live one now (its
                # memory, copied), then every one of the rollout's
                pol, st, first = self.tail_policy, copy.deepcopy(self._tail_state), True
                tail = self.tail
                if seq is None:   # the base policy as a candidate: it acts on the live observation too
                    seq, tail, first = (), self.horizon * self.hold + self.tail, False
                    st = self._tail_before
                for d in seq:
                    for _ in range(self.hold):
                        if pol is not None and not first:
                            st = self._follow(pol, e.observation(), st, False)[1]
                        first = False
                        r, term, trunc, _, _ = core.step(d)
                        ret += r
                        if term or trunc:
                            end = True
                            break
                    if end:
                        break
                for _ in range(0 if end else tail):
                    if pol is None:
                        dose = seq[-1]
                    else:
                        a, st = self._follow(pol, e.observation(), st, False)
                        dose = base.codec.doses(a)
                    r, term, trunc, _, _ = core.step(dose)
                    ret += r
                    if term or trunc:
                        break
                scores[f, c] = ret
        return scores

    def _start(self, base, future, seed):
        """Where future ``future`` starts: a copy of the live env with the future's random streams (``seed``)."""
        return copy_env(base, seed=seed)

    @staticmethod
    def _follow(pol, obs, state, start):
        """The tail policy's (action, memory) after one observation, its memory passed in explicitly."""
        a, new = pol.predict(obs, [state], np.array([start]), deterministic=True)
        return a, (new[0] if new is not None else None)

    def _track(self, base):
        """Bring the tail policy's memory to the live env's current observation (once per control step)."""
        core = base.core
        at = (core.tissue, core.t)
        if self.tail_policy is None or self._tail_seen == at:
            return
        prev = self._tail_seen
        start = prev is None or prev[0] is not core.tissue or prev[1] != core.t - 1
        if start and core.t != 0:
            raise RuntimeError(f"the planner's tail policy has not seen this episode's control steps before "
                               f"{core.t}: call act() from the episode's first step on (reset() starts one)")
        self._tail_before = None if start else copy.deepcopy(self._tail_state)   # its memory before this step
        self._tail_action, self._tail_state = self._follow(self.tail_policy, base.observation(),
                                                           None if start else self._tail_state, start)
        self._tail_seen = at

    @staticmethod
    def _corners(k):
        """The constant plans at the corners of the dose box (each therapy off or full), for k <= 3."""
        if k > 3:
            return []
        return [np.array([(m >> j) & 1 for j in range(k)], float) for m in range(2 ** k)]

    def _grid(self, codec, seqs):
        """Sequences as the env will dose them: through its action space and back (a discrete env's levels)."""
        flat = seqs.reshape(-1, seqs.shape[-1])
        return np.array([codec.doses(codec.action(d)) for d in flat]).reshape(seqs.shape)

    def plan(self, env) -> np.ndarray:
        """The doses (k,) in [0, 1] to give now: the first step of the best dose sequence found.

        :param env: the live :class:`~tissue_env.envs.TherapyEnv` (or a Gymnasium wrapper of one), after reset
            and before its episode's end; it is copied, never stepped.
        :returns: k doses, one per therapy, as the env's action space can give them.
        :raises ValueError: ``env`` is not a TherapyEnv or a wrapper of one.
        :raises RuntimeError: the env cannot step (not reset, ended, or left unusable).
        """
        base = _base(env)
        base.core.check_steppable()
        self._track(base)
        codec, k, H, C = base.codec, base.core.k, self.horizon, self.candidates
        plan_cfg = self._plan_config(base.config)
        warm = None
        if self._warm is not None and self._warm[0] is base.core.tissue and self._warm[1] == base.core.t:
            warm = self._warm[2]
        rng = self._rng
        mean = np.full((H, k), 0.5) if warm is None else warm.copy()
        std = np.full((H, k), _STD0)
        best, best_score = None, -math.inf
        for it in range(self.iterations):
            if self.method == "shooting":
                seqs = rng.uniform(0.0, 1.0, (C, H, k))
            else:
                seqs = np.clip(mean + std * rng.standard_normal((C, H, k)), 0.0, 1.0)
            if it == 0:   # the warm start and the constant bang-bang plans take the first slots (room allowing)
                fixed = ([warm] if warm is not None else []) + [np.broadcast_to(c, (H, k)) for c in self._corners(k)]
                for i, f in enumerate(fixed[: C - 1] if C > 1 else fixed[:1]):
                    seqs[i] = f
            seqs = self._grid(codec, seqs)
            per_future = self._rollouts(base, plan_cfg, seqs)
            scores = per_future.sum(axis=0) / len(self._future_seeds)
            i = int(np.argmax(scores))
            if scores[i] > best_score:
                best, best_score, best_futures = seqs[i].copy(), float(scores[i]), per_future[:, i]
            if self.method == "cem":
                elite = seqs[np.argsort(-scores, kind="stable")[: self.n_elite]]
                mean = elite.mean(axis=0)
                std = np.maximum(elite.std(axis=0), _STD_MIN)
        t = base.core.t
        if self.tail_policy is not None:   # the base policy itself is a candidate: a rollout planner improves on it
            own_futures = self._rollouts(base, plan_cfg, [None])[:, 0]
            own = float(own_futures.sum() / len(self._future_seeds))
            if own >= best_score or not self._sure(best_futures - own_futures):
                self._warm = (base.core.tissue, t + self.hold, best)
                self._now = (base.core.tissue, range(t, t + self.hold), None)   # follow the policy for the block
                self.last_score = own
                return base.codec.doses(self._tail_action)
        self._warm = (base.core.tissue, t + self.hold, np.concatenate([best[1:], best[-1:]]))
        self._now = (base.core.tissue, range(t, t + self.hold), best[0].copy())
        self.last_score = best_score
        return best[0].copy()

    def _sure(self, gain):
        """Whether a candidate's paired gain over the base policy, one per future, is ``switch_z`` standard errors
        above 0 (always, with ``switch_z`` 0 or a single future)."""
        if self.switch_z == 0 or len(gain) < 2:
            return True
        return float(gain.mean()) > self.switch_z * float(gain.std(ddof=1)) / math.sqrt(len(gain))

    def act(self, env):
        """The action to take now (what ``env.step`` takes): :meth:`plan`'s doses, planned afresh every ``hold``
        control steps of an episode and held in between (a new episode, or another env, plans at once).

        :param env: as for :meth:`plan`.
        :returns: an action of ``env.action_space``.
        :raises ValueError: as :meth:`plan`.
        :raises RuntimeError: as :meth:`plan`.
        """
        base = _base(env)
        now = self._now
        # within the block of the last plan, in the same episode (its tissue): the doses held
        if now is not None and now[0] is base.core.tissue and base.core.t in now[1]:
            base.core.check_steppable()
            self._track(base)
            return self._tail_action if now[2] is None else base.codec.action(now[2])
        return base.codec.action(self.plan(env))

    def episode(self, env, seed):
        """One planned episode from ``env.reset(seed=seed)``: the record
        :func:`tissue_env.evaluation.evaluate` gives per seed (return, outcome, steps, dose, toxicity, ...)
        plus ``seconds`` (its wall time).

        :param env: a :class:`~tissue_env.envs.TherapyEnv` (or a wrapper); it is reset and stepped.
        :param seed: the episode's seed (the patient), an integer >= 0.
        :returns: the episode's record (a dict).
        :raises ValueError: ``seed`` is not an integer >= 0, or ``env`` is not a TherapyEnv.
        """
        from tissue_env.evaluation import _record

        seed = _int("seed", seed, 0)
        c0 = time.perf_counter()
        self.reset()
        env.reset(seed=seed)
        ret, dose, tox, steps = 0.0, 0.0, 0.0, 0
        while True:
            _, r, term, trunc, info = env.step(self.act(env))
            ret += r
            steps += 1
            dose += float(np.sum(info["doses"]))
            tox = max(tox, float(info.get("toxicity", 0.0)))
            if term or trunc:
                break
        rec = _record(seed, ret, steps, dose, tox, info)
        rec["seconds"] = time.perf_counter() - c0
        return rec
