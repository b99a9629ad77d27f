"""The observation-only planner: model-predictive control that sees only
what an agent sees (issue 35's honest ceiling for a learner).

:class:`BeliefPlanner` is :class:`~agents.planner.Planner` with one change:
its futures start from a belief about the patient instead of from a copy of
the live env.  The belief is a particle filter over whole simulator states:

- **Prior**: ``particles`` patients of the training distribution (episodes
  reset with the first ``particles`` of ``prior_seeds``, by default
  :data:`~tissue_env.evaluation.TRAIN_SEEDS`: never the live patient's seed,
  never a validation or test patient), each an env of the live env's
  configuration.
- **Propagation**: every control step each particle is stepped with the
  doses the live env was given (read from the observation), at the
  planner's fidelity, with its own random streams (births, deaths, noise).
- **Weighting**: by the likelihood of the live observation given the
  particle's state, from the task's own observation model
  (:class:`~tissue_env.envs.clinic.Biopsy`): the burden marker,
  log-normal with ``marker_noise`` around the particle's tumour cells / n0;
  and each new biopsy result (``cells`` sampled cells, taken ``delay``
  steps earlier): the count of mutant cells, binomial on the particle's
  mutant fraction when it was taken, and each type's mean sampled area,
  normal around the particle's mean area of that type with the variance of
  a mean of that many cells (the particle's spread of areas plus the
  ``morphology_noise``).  Perimeters and shape indices are left out: per
  cell they follow the area, and counting them too would count the same
  evidence twice.
- **Resampling**: systematic, when the effective sample size falls below
  ``resample`` x ``particles``; a particle drawn more than once is copied
  with fresh random streams (:func:`~tissue_env.envs.copy_env` with a seed),
  so the copies spread.

At each decision the planner draws its ``futures`` starting states from the
weighted particles (systematic draw, the same draw for every candidate: common
random numbers), and scores candidates exactly as the full-information
planner does.  What it reads of the live env is its observation, its control
step and its action codec; never its tissue, patient or random streams.
"""
from __future__ import annotations

import math

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.snapshot import copy_env

from .planner import Planner, _base, _int

__all__ = ["BeliefPlanner"]


def _log_binom(k, n, p):
    """log P(k | Binomial(n, p)), -inf where impossible."""
    if p <= 0.0:
        return 0.0 if k == 0 else -math.inf
    if p >= 1.0:
        return 0.0 if k == n else -math.inf
    return (math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1) + k * math.log(p)
            + (n - k) * math.log1p(-p))


class BeliefPlanner(Planner):
    """Model-predictive control on a particle belief about the patient, built from the observations alone.

    :param particles: patients in the belief (>= 2).
    :param prior_seeds: where the prior's patients come from: a sequence of at least ``particles`` episode seeds
        (None: :data:`~tissue_env.evaluation.TRAIN_SEEDS`, the training patients); the first ``particles`` are used.
    :param resample: resample when the effective sample size is below this fraction of ``particles``, in (0, 1].
    :param planner: every keyword of :class:`~agents.planner.Planner` (horizon, hold, candidates, futures,
        iterations, method, elite_frac, fidelity, seed, tail, tail_policy, switch_z), meaning what it means there.
    :raises ValueError: any parameter outside what is allowed (named, with its value), before anything is set.
    """

    def __init__(self, particles=32, prior_seeds=None, resample=0.5, **planner):
        particles = _int("particles", particles, 2)
        if prior_seeds is None:
            from tissue_env.evaluation import TRAIN_SEEDS

            prior_seeds = TRAIN_SEEDS
        try:
            seeds = [int(s) for s in list(prior_seeds)[:particles]]
        except (TypeError, ValueError):
            raise invalid("prior_seeds", prior_seeds, "None or a sequence of integer seeds >= 0") from None
        if len(seeds) < particles or any(s < 0 for s in seeds):
            raise invalid("prior_seeds", prior_seeds, f"None or at least particles = {particles} seeds >= 0")
        if isinstance(resample, (bool, np.bool_)) or not isinstance(resample, (int, float, np.floating)) or \
                not (0 < resample <= 1):
            raise invalid("resample", resample, "a number in (0, 1]")
        self.particles, self.prior_seeds, self.resample = particles, seeds, float(resample)
        self._prior = {}   # live config -> the prior's envs at reset (copied at every episode's start)
        self._ix = None    # (live config, its observation index)
        super().__init__(**planner)

    def reset(self):
        """Forget the episode (its belief and warm start) and restart the planner's random streams."""
        super().reset()
        self._belief_rng = np.random.default_rng([self.seed, 2])
        self._belief = None    # (tissue, control step): the live step the belief is for
        self._envs, self._logw, self._stats = [], None, []
        self._draw = []
        self._n_copies = 0
        self.resampled = 0      # resampling events in this episode
        self.lost = 0           # steps at which no particle could explain the observation (weights reset)
        self.stranded = 0       # decisions with no particle alive (the base policy's dose, or the last one, given)

    # ------------------------------------------------------------ the belief
    def _prior_envs(self, cfg):
        got = self._prior.get(id(cfg))
        if got is None or got[0] is not cfg:
            from tissue_env.envs.therapy_env import TherapyEnv

            envs = []
            for s in self.prior_seeds:
                e = TherapyEnv(cfg)
                e.reset(seed=s)
                envs.append(e)
            got = self._prior[id(cfg)] = (cfg, envs)
        return got[1]

    def _index(self, cfg):
        got = self._ix
        if got is None or got[0] is not cfg:
            from tissue_env.envs.layout import obs_layout

            got = self._ix = (cfg, obs_layout(cfg).index)
        return got[1]

    def _given(self, cfg, obs):
        """The doses the live env was last given, as its observation shows them."""
        ix = self._index(cfg)
        return np.array([obs[ix[f"dose_{th.name}"]] for th in cfg.therapies], float)

    def _snapshot(self, env):
        """What a biopsy of this particle would be drawn from, now: (cells, per type (count, mean area, variance of
        area))."""
        tis = env.core.tissue
        ct, a = tis.cell_types, tis.areas()
        per = []
        for j in range(len(env.config.type_names)):
            sel = ct == j
            m = int(sel.sum())
            per.append((m, float(a[sel].mean()) if m else 0.0, float(a[sel].var()) if m > 1 else 0.0))
        return tis.n, per

    def _loglik(self, env, obs, ix, bio, biopsy_at):
        """log p(observation | particle): the marker, and the new biopsy's result when there is one."""
        cfg = env.config
        burden = float(env.core.summary()[1:, 0].sum()) / cfg.n0
        m = float(obs[ix["marker"]])
        if burden <= 0.0 or m <= 0.0:
            ll = 0.0 if (burden <= 0.0) == (m <= 0.0) else -math.inf
        else:
            ll = -0.5 * ((math.log(m) - math.log(burden)) / max(bio.marker_noise, 1e-6)) ** 2
        if biopsy_at is None or not math.isfinite(ll):
            return ll
        n, per = biopsy_at
        drawn = min(bio.cells, n)
        names = cfg.type_names
        counts = [0] * len(names)
        for j, tn in enumerate(names[1:], start=1):
            counts[j] = int(round(float(obs[ix[f"biopsy_f_{tn}"]]) * drawn))
            ll += _log_binom(counts[j], drawn, per[j][0] / n if n else 0.0)
        counts[0] = drawn - sum(counts[1:])
        if counts[0] < 0 or not math.isfinite(ll):
            return -math.inf
        s2 = bio.morphology_noise ** 2
        for j, tn in enumerate(names):
            c = counts[j]
            if c == 0:
                continue
            k, mu, var = per[j]
            if k == 0:
                return -math.inf
            v = (var + s2 * (mu * mu + var)) / c
            ll += -0.5 * (float(obs[ix[f"biopsy_area_{tn}"]]) - mu) ** 2 / v - 0.5 * math.log(2 * math.pi * v)
        return ll

    def _fresh_seed(self):
        self._n_copies += 1
        return int(np.random.SeedSequence([self.seed, 3, self._n_copies]).generate_state(1)[0])

    def _update(self, base):
        """Bring the belief to the live env's current control step (once per step): propagate, weigh, resample."""
        core = base.core
        at = (core.tissue, core.t)
        if self._belief == at:
            return
        prev = self._belief
        cfg, bio = base.config, base.config.biopsy
        ix = self._index(cfg)
        obs = base.observation()
        t = core.t
        plan_cfg = self._plan_config(cfg)
        if prev is None or prev[0] is not core.tissue or prev[1] != t - 1:
            if t != 0:
                raise RuntimeError(f"the belief planner has not seen this episode's control steps before {t}: "
                                   f"call act() from the episode's first step on (reset() starts one)")
            self._envs = [copy_env(e) for e in self._prior_envs(cfg)]
            for e in self._envs:
                if plan_cfg is not e.config:
                    e.config = e.core.cfg = plan_cfg
            self._logw = np.zeros(len(self._envs))
            self._stats = [{} for _ in self._envs]
        else:
            doses = self._given(cfg, obs)
            for i, e in enumerate(self._envs):
                if not math.isfinite(self._logw[i]):
                    continue
                try:
                    _, term, trunc, _, _ = e.core.step(doses)
                except (RuntimeError, ValueError):   # a particle that cannot go on explains nothing more
                    term, trunc = True, False
                if term or trunc:
                    self._logw[i] = -math.inf
        taken = None
        if t >= 1 and float(obs[ix["biopsy_new"]]) > 0.5:
            taken = t - int(round(float(obs[ix["biopsy_age"]]) * cfg.horizon))
        for i, e in enumerate(self._envs):
            if not math.isfinite(self._logw[i]):
                continue
            if t % bio.every == 0:
                self._stats[i][t] = self._snapshot(e)
            self._logw[i] += self._loglik(e, obs, ix, bio, None if taken is None else self._stats[i].get(taken))
            if taken is not None:   # a result is used once: its record goes
                self._stats[i].pop(taken, None)
        if not np.isfinite(self._logw).any():
            self.lost += 1
            alive = [i for i, e in enumerate(self._envs) if e.core.unusable is None and e.core.ended is None]
            self._logw = np.full(len(self._envs), -math.inf)
            self._logw[alive] = 0.0
        else:
            self._logw -= self._logw[np.isfinite(self._logw)].max()
            w = self.weights
            if 1.0 / float(np.sum(w * w)) < self.resample * len(w):
                self._resample(w)
        self._belief = at

    def observe(self, env):
        """Bring the belief to the live env's current control step (:meth:`act` does this every step): propagate
        the particles with the doses given, weigh them by the observation, resample when the weights have
        concentrated.  Once per control step; from the episode's first step on.

        :param env: the live env (its observation and control step are read, nothing else).
        :raises ValueError: ``env`` is not a TherapyEnv with biopsy observations.
        :raises RuntimeError: the belief missed earlier control steps of this episode.
        """
        base = _base(env)
        self._check(base)
        self._update(base)

    @staticmethod
    def _check(base):
        if base.config.observation != "biopsy":
            raise invalid("env", base, "an env with observation='biopsy' (the belief's likelihood is the clinic's "
                                       "observation model); on exact observations use Planner")

    @property
    def weights(self) -> np.ndarray:
        """The belief's normalised weights, one per particle (all 0 when no particle is alive)."""
        if self._logw is None or not np.isfinite(self._logw).any():
            return np.zeros(0 if self._logw is None else len(self._logw))
        w = np.exp(self._logw - self._logw.max())   # exp(-inf) = 0: an ended particle weighs nothing
        return w / w.sum()

    def belief(self, key):
        """The belief's probability of a patient property: the weights summed by ``key(patient)``.

        :param key: a function of a particle's :class:`~tissue_env.envs.patients.Patient` (e.g.
            ``lambda p: p.variant``), returning something hashable.
        :returns: ``{value: probability}``.
        """
        out = {}
        for e, w in zip(self._envs, self.weights):
            k = key(e.core.patient)
            out[k] = out.get(k, 0.0) + float(w)
        return out

    def _systematic(self, w, n):
        u = (self._belief_rng.uniform() + np.arange(n)) / n
        return np.minimum(np.searchsorted(np.cumsum(w), u), len(w) - 1)

    def _resample(self, w):
        picks = self._systematic(w, len(w))
        envs, stats, seen = [], [], set()
        for i in picks:
            i = int(i)
            if i in seen:
                e = copy_env(self._envs[i], seed=self._fresh_seed())   # a copy shares its source's config
            else:
                e = self._envs[i]
                seen.add(i)
            envs.append(e)
            stats.append(dict(self._stats[i]))
        self._envs, self._stats = envs, stats
        self._logw = np.zeros(len(envs))
        self.resampled += 1

    # ------------------------------------------------------------ planning on the belief
    def _track(self, base):
        self._check(base)
        super()._track(base)
        self._update(base)

    def plan(self, env) -> np.ndarray:
        """As :meth:`Planner.plan <agents.planner.Planner.plan>`, its futures starting from the belief.

        :param env: the live env; only its observation, control step and action codec are read.
        :returns: k doses, one per therapy; where no particle is alive any more (each has ended while the patient
            goes on; counted in ``stranded``), the base policy's doses (``tail_policy``), else the last ones given.
        :raises ValueError: ``env`` is not a TherapyEnv with biopsy observations.
        :raises RuntimeError: the env cannot step.
        """
        base = _base(env)
        base.core.check_steppable()
        self._track(base)
        w = self.weights
        t = base.core.t
        if not w.any():   # every particle has ended while the patient goes on: nothing to plan on
            self.stranded += 1
            self._warm = None
            if self.tail_policy is not None:
                self._now = (base.core.tissue, range(t, t + self.hold), None)
                return base.codec.doses(self._tail_action)
            doses = self._given(base.config, base.observation())
            self._now = (base.core.tissue, range(t, t + self.hold), doses)
            return doses.copy()
        self._draw = [self._envs[int(i)] for i in self._systematic(w, len(self._future_seeds))]
        return super().plan(env)

    def _start(self, base, future, seed):
        return copy_env(self._draw[future], seed=seed)
