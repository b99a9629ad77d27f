"""The tasks' reference policies: scripted controllers that exploit each
task's trade-off (see ``tissue_env.envs.tasks``), and the oracles that see
what the clinician cannot.  All answer the common ``predict()`` call and
re-decide from every observation.
"""
from __future__ import annotations

import math

import numpy as np

from tissue_env._checks import invalid
from tissue_env.envs.config import TherapyConfig

from .base import Agent


class AdaptiveTherapy(Agent):
    """Adaptive therapy on the tumour burden b (the tumour fraction, or the
    marker under biopsies).

    ``mode="zhang"`` (default): Zhang et al. (2017)'s on/off rule: full dose
    of ``therapies`` (default all) from the start; off once b has fallen to
    ``stop_at`` x its starting value b0; on again once it is back to
    ``restart_at`` x b0.  Zhang's trial used 0.5 and 1.0; the defaults, 1.1
    and 1.3, contain the tumour near its starting burden instead (treat only
    when it nears progression), which holds a resistant clone back longer in
    the resistance task (python -m studies.tasks.discrimination).
    ``mode="hold"``: hold the sensitive fraction (``f_m`` where a
    resistant type is observed, else b) at its starting value with a
    proportional-integral rule, ``dose = clip(d0 + kp e + ki sum e)``,
    ``e = (f - f_start) / f_start``, so the sensitive population stays large
    enough to hold a resistant clone back while its growth is cancelled;
    the integral finds the patient's own neutral dose, which no constant can.

    :param config: the env's TherapyConfig.
    :param mode: ``"zhang"`` (on/off) or ``"hold"`` (proportional-integral).
    :param stop_at: "zhang": stop dosing once b has fallen to this multiple of b0.
    :param restart_at: "zhang": dose again once b is back to this multiple (``0 <= stop_at <= restart_at``).
    :param therapies: the indices of the therapies it gives (None: all).
    :param d0: "hold": the dose at zero error.
    :param kp: "hold": the proportional gain.
    :param ki: "hold": the integral gain.
    :raises ValueError: for an unknown mode or thresholds out of order.
    """

    name = "adaptive"

    def __init__(self, config: TherapyConfig, mode="zhang", stop_at=1.1, restart_at=1.3, therapies=None, d0=0.5,
                 kp=4.0, ki=0.2):
        super().__init__(config)
        if mode not in ("zhang", "hold"):
            raise invalid("mode", mode, "'zhang', 'hold'")
        if not (0 <= stop_at <= restart_at):
            raise ValueError(f"stop_at = {stop_at!r}, restart_at = {restart_at!r} are invalid; allowed: "
                             f"0 <= stop_at <= restart_at")
        self.mode = mode
        self.stop_at, self.restart_at = float(stop_at), float(restart_at)
        self.d0, self.kp, self.ki = float(d0), float(kp), float(ki)
        self.which = list(range(self.k)) if therapies is None else list(therapies)
        self._b = self.ix["f"] if "f" in self.ix else self.ix["marker"]
        self._bm = self.ix.get("f_m", self._b)   # with a resistant type observed, hold the sensitive one

    def doses(self, obs):
        """The doses of the on/off or the proportional-integral rule.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        b = float(obs[self._b])
        d = np.zeros(self.k)
        if self.mode == "hold":
            b = float(obs[self._bm])
            b0, acc = self._state if self._state is not None else (max(b, 1e-6), 0.0)
            err = (b - b0) / b0
            acc += err
            self._state = (b0, acc)
            d[self.which] = float(np.clip(self.d0 + self.kp * err + self.ki * acc, 0.0, 1.0))
            return d
        b0, on = self._state if self._state is not None else (b, True)
        if on and b <= self.stop_at * b0:
            on = False
        elif not on and b >= self.restart_at * b0:
            on = True
        self._state = (b0, on)
        if on:
            d[self.which] = 1.0
        return d


class ToxicityAware(Agent):
    """Dose as much as the toxicity allows: each step the largest dose (on a
    grid of 0.05) for which the toxicity, predicted with the config's PK and
    recovery and this patient's sensitivity, stays under ``margin`` x the
    limit over the next ``lookahead`` steps with no further dose.  The
    sensitivity is estimated from the observed toxicity increments (the
    most sensitive patient of the variation until the first increment, or
    the true one if ``known_gain`` is given: the oracle).  The first steps
    thus load, the later ones maintain what the recovery removes.

    :param config: the env's TherapyConfig, with ``pk`` and ``toxicity``.
    :param margin: the fraction of the toxicity limit the prediction must stay under.
    :param lookahead: the control steps the prediction looks ahead.
    :param known_gain: None (estimate the patient's sensitivity), or the true one (the oracle).
    :raises ValueError: for a config without pk or toxicity.
    """

    name = "toxicity_aware"

    def __init__(self, config: TherapyConfig, margin=0.9, lookahead=12, known_gain=None):
        super().__init__(config)
        if config.pk is None or config.toxicity is None:
            raise ValueError("ToxicityAware needs a config with pk and toxicity; allowed: e.g. the toxicity task")
        self.margin, self.lookahead, self.known_gain = float(margin), int(lookahead), known_gain
        dt = config.control_interval
        self.dC = math.exp(-dt / config.pk.tau)
        self.dT = math.exp(-dt / config.toxicity.tau)
        self.rate = np.array([t.toxicity for t in config.therapies]) * dt
        var = config.variation
        self.g_max = var.toxicity_gain[1] if var is not None else 1.0
        self.levels = np.linspace(0.0, 1.0, 21)

    def doses(self, obs):
        """The largest dose the predicted toxicity allows.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        cfg = self.config
        ix = self.ix
        lim = cfg.toxicity.limit
        T = float(obs[ix["toxicity"]]) * lim
        e = np.array([obs[ix[f"effect_{t.name}"]] for t in cfg.therapies], dtype=np.float64)
        C = cfg.pk.ec50 * e / np.maximum(1.0 - e, 1e-9)
        st = self._state or {"T": None, "C": None, "g": self.known_gain}
        if st["T"] is not None and self.known_gain is None:
            inc = float(self.rate @ C)
            if inc > 1e-6:
                g = (T - st["T"] * self.dT) / inc
                st["g"] = g if st["g"] is None else 0.5 * (st["g"] + g)
        g = st["g"] if st["g"] is not None else self.g_max
        g = max(g, 1e-3)
        best = 0.0
        for d in self.levels:       # the same dose for every therapy (one-therapy tasks: exact)
            c = C * self.dC + d
            t = T * self.dT + g * float(self.rate @ c)
            ok = t <= self.margin * lim
            for _ in range(self.lookahead):
                if not ok:
                    break
                c = c * self.dC
                t = t * self.dT + g * float(self.rate @ c)
                ok = t <= self.margin * lim
            if ok:
                best = d
        st["T"], st["C"] = T, C * self.dC + best
        self._state = st
        return np.full(self.k, best)


class ResidentLossFeedback(Agent):
    """For the collateral task: dose the poorly selective a0-raising therapy
    as hard as this patient's tissue can take, read from its mechanics.

    Raising the residents' preferred area a0 by the therapy's side effect
    shrinks the tissue towards ``N_ss = n0 / a0_r`` (area-coupled growth
    equilibrates every type at its own a0), and the tissue collapses below
    ``n_bounds[0] * n0``; patients differ in their residents' own a0.  Each
    step the agent reads the residents' current preferred area from their
    observed mean area, perimeter and pressure (``P = -K (a - a0) - Gamma p
    (p - p0) / (2 a)`` solved for a0), subtracts the shift its last doses
    gave them, averages the estimates of the untreated value, and doses the
    a0-raising therapies (``acts_on="mutant"`` shifting a0) at the largest
    level whose predicted ``N_ss / n0`` stays ``margin`` above the collapse
    bound; the dose is scaled down further by ``(N / n0 - bound) / guard``
    when the observed ``N / n0`` comes within ``guard`` of the bound (the
    observed tissue loss drives it down).  Other mutant-directed therapies
    get ``other``, resident-only ones ``protect``.  ``known_a0=True`` reads
    the residents' a0 factor from a privileged observation instead (measured:
    no better than the estimate, which is within ~0.01 from the first step).
    Assumes additive shifts and the "paper" convention (K, Gamma as written).

    :param config: the env's TherapyConfig.
    :param margin: how far above the collapse bound the predicted ``N_ss / n0`` must stay.
    :param guard: the distance to the bound of the observed ``N / n0`` below which the dose is scaled down.
    :param other: the dose of the other mutant-directed therapies.
    :param protect: the dose of the resident-only therapies.
    :param known_a0: read the residents' a0 factor from a privileged observation (the oracle).
    :raises ValueError: for ``known_a0`` without a privileged observation.
    """

    name = "resident_loss_feedback"

    def __init__(self, config: TherapyConfig, margin=0.05, guard=0.05, other=1.0, protect=0.8, known_a0=False):
        super().__init__(config)
        self.margin, self.guard, self.other, self.protect = float(margin), float(guard), float(other), float(protect)
        self.known_a0 = bool(known_a0)
        if known_a0 and "factor_a0" not in self.ix:
            raise ValueError("known_a0=True needs a privileged observation with factor_a0 "
                             "(TherapyConfig.privileged=True)")
        th = config.therapies
        self.raise_ = np.array([t.acts_on == "mutant" and any(s.param == "a0" for s in t.shifts) for t in th])
        self.mut = np.array([t.acts_on == "mutant" for t in th])
        e0 = np.zeros(self.k)
        r0 = config.cell_types(e0)[0]
        self.a0_base, self.p0_base = r0.a0, r0.p0
        # the residents' a0 and p0 shifts per unit dose of each therapy (all shifts here are additive)
        self.da0 = np.array([config.cell_types(np.eye(self.k)[j])[0].a0 - r0.a0 for j in range(self.k)])
        self.dp0 = np.array([config.cell_types(np.eye(self.k)[j])[0].p0 - r0.p0 for j in range(self.k)])
        self.K, self.gamma = r0.K, r0.gamma
        self.n_lo = config.n_bounds[0]

    def _resident_a0(self, obs, last):
        ix = self.ix
        if self.known_a0:
            return self.a0_base * float(obs[ix["factor_a0"]])
        a, p, P = float(obs[ix["area_r"]]), float(obs[ix["perim_r"]]), float(obs[ix["pressure_r"]])
        p0 = self.p0_base + float(self.dp0 @ last)
        a0_now = a + (P + self.gamma * p * (p - p0) / (2.0 * a)) / self.K
        return a0_now - float(self.da0 @ last)

    def doses(self, obs):
        """The a0-raising dose this patient's tissue can take.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        st = self._state or {"last": np.zeros(self.k), "est": []}
        st["est"].append(self._resident_a0(obs, st["last"]))
        a0r = float(np.mean(st["est"]))
        # largest common dose u of the a0-raising therapies with a0r + u * sum(da0) <= 1 / (n_lo + margin)
        room = 1.0 / (self.n_lo + self.margin) - a0r - float(self.da0[~self.raise_] @ np.where(
            self.mut[~self.raise_], self.other, self.protect))
        per = float(self.da0[self.raise_].sum())
        u = float(np.clip(room / per, 0.0, 1.0)) if per > 0 else 1.0
        n = float(obs[self.ix["n_over_n0"]])
        u *= float(np.clip((n - self.n_lo) / self.guard, 0.0, 1.0)) if self.guard > 0 else 1.0
        d = np.where(self.raise_, u, np.where(self.mut, self.other, self.protect))
        st["last"] = d
        self._state = st
        return d


class PhenotypeInference(Agent):
    """For the hidden-phenotype task: infer from the biopsies whether the
    mutant's advantage is in a0 or p0, then dose only the therapy that
    targets it, at the level the no-growth-mixture predictor, run on the
    inferred phenotype, says makes its selection coefficient negative
    (``predictor="mixture"``; ``"full"`` doses it fully).

    Inference (measured: python -m studies.tasks.discrimination prints the gaps): in the
    solid resident tissue a0 mutants are smaller than the residents, p0
    mutants larger (their shape index gap is within the biopsy noise).  The
    agent averages the mutant-minus-resident area gap of the biopsies taken
    before it first doses and calls the phenotype "a0" below ``cut``;
    before the first biopsy with mutant cells it doses nothing.  ``skip``
    ignores the first biopsies with mutant cells (dosing nothing until one
    is read): the one taken at reset comes before an a0 mutant has shrunk
    (its gap is near 0 at every size, and a p0 mutant's shrinks with the
    lesion's size), so at 1,600 cells the default reading calls 6 of the
    first 20 training patients wrong and the second biopsy's (``skip=1``,
    ``cut=-0.05``) none (python -m studies.tasks.biopsy_gaps, docs/tasks.md).
    ``oracle=True`` reads the phenotype from a privileged observation instead.

    :param config: the env's TherapyConfig, with variants "a0" and "p0" and a therapy targeting each.
    :param cut: the mean area gap (mutant minus resident) below which the phenotype is called "a0".
    :param predictor: ``"mixture"`` (the no-growth-mixture's dose) or ``"full"`` (full dose).
    :param margin: the s the mixture's dose must reach below 0.
    :param skip: how many of the first biopsies with mutant cells to ignore (an integer >= 0).
    :param oracle: read the phenotype from a privileged observation.
    :param cache_dir: the mixture predictor's cache (None: its default).
    :param mixture_kwargs: further options of :func:`~agents.mixture.predicted_s`, or None.
    :raises ValueError: for a config without those variants and therapies, ``oracle`` without a privileged
        observation, an unknown predictor, or a ``skip`` that is not an integer >= 0.
    """

    name = "phenotype_inference"

    def __init__(self, config: TherapyConfig, cut=0.06, predictor="mixture", margin=0.1, skip=0,
                 oracle=False, cache_dir=None, mixture_kwargs=None):
        super().__init__(config)
        var = config.variation
        names = [v.name for v in var.variants] if var is not None else []
        if sorted(names) != ["a0", "p0"]:
            raise ValueError(f"PhenotypeInference needs variants 'a0' and 'p0'; the config has {names}")
        self.target = {t.target: j for j, t in enumerate(config.therapies) if t.target is not None}
        if sorted(self.target) != ["a0", "p0"]:
            raise ValueError("PhenotypeInference needs one therapy targeting 'a0' and one targeting 'p0'")
        if oracle and "variant_a0" not in self.ix:
            raise ValueError("oracle=True needs a privileged observation (TherapyConfig.privileged=True)")
        if predictor not in ("mixture", "full"):
            raise invalid("predictor", predictor, "'mixture', 'full'")
        if isinstance(skip, bool) or not isinstance(skip, (int, np.integer)) or skip < 0:
            raise invalid("skip", skip, "an integer >= 0")
        self.cut, self.oracle, self.skip = float(cut), bool(oracle), int(skip)
        self.level = {"a0": 1.0, "p0": 1.0}
        if predictor == "mixture":
            self.level = self._mixture_levels(margin, cache_dir, mixture_kwargs or {})

    def _mixture_levels(self, margin, cache_dir, kw):
        """Per phenotype: the cheapest dose of its therapy with predicted s <= -margin (mid-range phenotype)."""
        from .mixture import predicted_s

        cfg = self.config
        out = {}
        for v in cfg.variation.variants:
            shifts = {p: 0.5 * (lo + hi) for p, (lo, hi) in v.shifts.items()}
            j = self.target[v.name]
            levels = np.linspace(0.0, 1.0, 6)
            cands = []
            for d in levels:
                e = np.zeros(self.k)
                e[j] = d
                r, m = cfg.cell_types(e, variant=v.name, variant_shifts=shifts, kernel=True)[:2]
                cands.append((r, m))
            s = predicted_s(cands, dt=cfg.dt, cache_dir=cache_dir, **kw)
            ok = np.flatnonzero(s <= -margin)
            out[v.name] = float(levels[ok[0]]) if len(ok) else 1.0
        return out

    def phenotype(self, obs):
        """The phenotype called so far (kept once dosing starts).

        :param obs: one observation vector.
        :returns: ``"a0"``, ``"p0"``, or None before the first biopsy with mutant cells.
        """
        ix = self.ix
        if self.oracle:
            return "a0" if obs[ix["variant_a0"]] > 0.5 else "p0"
        st = self._state or {"ga": [], "dosed": False, "call": None, "skipped": 0}
        # evidence only from biopsies of the untreated tumour: a therapy changes the mutant's morphology
        # (lowering a p0 mutant's p0 also shrinks it), so the first decision is kept once treatment starts
        if obs[ix["biopsy_new"]] > 0.5 and obs[ix["biopsy_f_m"]] > 0 and obs[ix["biopsy_area_r"]] > 0 \
                and not st["dosed"]:
            if st["skipped"] < self.skip:
                st["skipped"] += 1
            else:
                st["ga"].append(float(obs[ix["biopsy_area_m"]] - obs[ix["biopsy_area_r"]]))
                st["call"] = "a0" if float(np.mean(st["ga"])) < self.cut else "p0"
        self._state = st
        return st["call"]

    def doses(self, obs):
        """The dose of the therapy that targets the phenotype called.

        :param obs: one observation vector.
        :returns: one dose per therapy, in [0, 1].
        """
        ph = self.phenotype(obs)
        d = np.zeros(self.k)
        if ph is not None:
            d[self.target[ph]] = self.level[ph]
            if self._state is not None:
                self._state["dosed"] = True
        return d


def reference_policy(task_id: str, config: TherapyConfig, **kwargs) -> Agent:
    """The reference agent of a task (``tissue_env.envs.TASKS``).

    :param task_id: a registered id or preset name of a task with a reference policy.
    :param config: the env's TherapyConfig.
    :param kwargs: options of the agent's constructor.
    :returns: the agent.
    :raises ValueError: for a task without a reference policy.
    """
    from tissue_env.envs import ENV_IDS, preset_name

    name = preset_name(task_id)
    table = {"resistance": AdaptiveTherapy, "toxicity": ToxicityAware, "collateral": ResidentLossFeedback,
             "hidden": PhenotypeInference}
    if name not in table:
        raise ValueError(f"reference_policy: task {task_id!r} has no reference policy; allowed: "
                         f"{[k for k, v in ENV_IDS.items() if v in table]}")
    return table[name](config, **kwargs)
