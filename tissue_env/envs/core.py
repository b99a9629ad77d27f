"""The simulation behind every therapy environment (no Gymnasium or
PettingZoo here): draw a patient, build the episode's tissue, turn doses into
effects (pharmacokinetics) and cell types, advance, track toxicity, observe
(exact or biopsy), reward and end.

The observation vector is described in :mod:`tissue_env.envs.layout`; the
reward and the ends of an episode in :class:`~tissue_env.envs.config.RewardWeights`
and :class:`~tissue_env.envs.config.TherapyConfig`.

Image: the tissue rasterised on an ``image_size`` square grid over the box
(each pixel takes the type of the nearest cell centre, i.e. of the Voronoi
cell it lies in, periodic): 0 resident, 255 mutant, 128 resistant, uint8,
shape (1, S, S) channel-first or (S, S, 1) channel-last.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..sim.errors import SimulationError
from ..sim.growth import Growth
from ..sim.guard import WorkBudgetError
from .config import TherapyConfig
from .layout import obs_layout
from .patients import Patient
from .start import (  # noqa: F401  (importable from here as before)
    PH_SEED,
    PH_STEPS,
    TEMPLATE_RELAX,
    TEMPLATES,
    build_tissue,
    homeostatic_pressure_of,
)

COLOURS = np.array([[140, 190, 240], [235, 110, 85], [150, 80, 170]], dtype=np.uint8)
IMAGE_LEVELS = np.array([0, 255, 128], dtype=np.uint8)
FAILURES = ("fixed", "progression", "toxicity", "collapse")


class TherapyCore:
    """One episode of a therapy on an invading tumour."""

    def __init__(self, cfg: TherapyConfig, tumour=False):
        self.cfg = cfg
        self.use_tumour = tumour
        self.layout = obs_layout(cfg)
        self._index = self.layout.index
        self.tissue = None
        self.k = len(cfg.therapies)
        self.doses = np.zeros(self.k)
        self.tumour = {p: 0.0 for p in cfg.tumour_shifts}
        self.t = 0
        self.ended = None
        self.unusable = None         # why the env cannot step until reset() (a step interrupted after it advanced)
        self.collapse_detail = ""    # why the episode ended "collapse" when the tissue stiffened past the bound
        self._past_tissue = False    # within a step: the tissue has stepped
        self._types_key = None
        self._summary = None
        self._pk_decay = math.exp(-cfg.control_interval / cfg.pk.tau) if cfg.pk is not None else 0.0
        self._tox_decay = math.exp(-cfg.control_interval / cfg.toxicity.tau) if cfg.toxicity is not None else 0.0
        self._tox_rate = np.array([t.toxicity for t in cfg.therapies])
        ix = self._index                     # fixed slots of the vector observation
        self._nt = len(cfg.type_names)
        self._i_n = ix.get("n_over_n0")
        self._i_dose = ix[f"dose_{cfg.therapies[0].name}"]
        self._i_eff = ix[f"effect_{cfg.therapies[0].name}"] if cfg.pk is not None else None
        self._i_tox = ix.get("toxicity")
        self._lo, self._hi = self.layout.low, self.layout.high
        # the resident as the simulator gets it, no therapy and no patient: what template tissues relax as
        self._resident0 = cfg.cell_types(np.zeros(self.k), kernel=True)[0]

    # --------------------------------------------------------------- episode
    def reset(self, seed: int):
        cfg = self.cfg
        prng = np.random.default_rng([seed, 1])        # the patient's draws: never the tissue's stream
        self.patient = Patient(cfg, prng)
        self._bio_rng = np.random.default_rng([seed, 2])
        mutation = ((1, 2, cfg.mutation_rate),) if cfg.mutation_rate > 0 else ()
        growth = Growth(law=cfg.growth_law, sampler=cfg.sampler,
                        max_cells=int(math.ceil(cfg.n_bounds[1] * cfg.n0)) + 16, mutation=mutation)
        self.doses = np.zeros(self.k)
        self.conc = np.zeros(self.k)
        self.effects = np.zeros(self.k)
        self.tox = 0.0
        self.tumour = {p: 0.0 for p in cfg.tumour_shifts}
        types = self._cell_types()
        t = build_tissue(cfg, types, seed, prng, self._resident0)
        if cfg.growth_law == "pressure":
            growth = Growth(law="pressure", P_h=homeostatic_pressure_of(cfg, types[0]), sampler=cfg.sampler,
                            max_cells=growth.max_cells, mutation=mutation)
        t.growth = growth
        if cfg.warmup > 0:
            # without growth: the types' growth rates set to 0 (lam = r0 = 0; the mechanics do not read them), so
            # no cell divides or dies and the trajectory is the one a growth-less tissue takes, through the
            # step loop the episode runs anyway (one compiled specialisation instead of two: the cold start)
            t.types = tuple(ct.replace(lam=0.0, r0=0.0) for ct in types)
            try:  # substep: the guard splits steps a stiff type needs (the config's work budget bounds them)
                t.step(int(round(cfg.warmup / cfg.dt_warmup)), cfg.dt_warmup, substep=True)
            except (SimulationError, WorkBudgetError) as e:   # the substep budget, within the call or up front
                raise SimulationError(f"reset(seed={seed}): the warm-up ({cfg.warmup:g} time units without growth) "
                                      f"failed: {e}", step=getattr(e, "step", -1), cell=getattr(e, "cell", -1),
                                      bound=getattr(e, "bound", ""), kind=getattr(e, "kind", "budget")) from None
            t.types = types
        self.tissue = t
        self._types_key = (tuple(self.effects.tolist()), tuple(self.tumour.values()))
        self._summary = None
        self.t = 0
        self.ended = None
        self.unusable = None
        self.collapse_detail = ""
        summ = self.summary()
        self.n_res0 = max(1.0, float(summ[0, 0]))
        self._pending = []           # biopsies taken, not yet available: (available at, taken at, values)
        self._biopsy = None          # the latest available: (taken at, values)
        self._biopsy_new = False
        self._marker = 0.0
        if cfg.biopsy is not None:
            self._observe_clinic()
        return self.info(reason="running")

    def _cell_types(self):
        p = self.patient
        return self.cfg.cell_types(self.effects, self.tumour, variant=p.variant, variant_shifts=p.shifts,
                                   factors=p.factors, kernel=True)

    def _apply_types(self):
        key = (tuple(self.effects.tolist()), tuple(self.tumour.values()))
        if key == self._types_key:
            return
        self.tissue.types = self._cell_types()
        self._types_key = key

    def check_steppable(self):
        """RuntimeError unless a step may follow: after reset(), before the episode's end, not interrupted."""
        if self.tissue is None:
            raise RuntimeError("step() before reset()")
        if self.unusable is not None:
            raise RuntimeError(f"step() after {self.unusable}: the env is unusable until reset()")
        if self.ended is not None:
            raise RuntimeError(f"step() after the episode ended ({self.ended!r} at control step {self.t}); "
                               f"call reset()")

    def step(self, doses, tumour=None):
        """Advance one control interval; doses already validated.
        Returns (reward, terminated, truncated, reason, error).

        Interrupted (Ctrl-C's KeyboardInterrupt, or any exception the step does not turn into an end) while the
        tissue is being stepped (or before): the tissue restores itself to the start of its call, and so does
        everything this step had changed (doses, concentrations, effects, the tumour's offsets, the cell types;
        toxicity, the clock and the biopsies move only after the tissue), so that the env is exactly as before
        the step and the next step is the one an uninterrupted env takes.  Interrupted after the tissue has
        advanced (the few Python lines after its step): ``unusable`` says so, and every step raises
        RuntimeError until reset()."""
        self.check_steppable()
        tis = self.tissue
        # what changes before the tissue's step (each replaced, never changed in place: references suffice)
        saved = (self.doses, self.conc, self.effects, self.tumour, self._types_key, self._summary, tis.types)
        steps0, saved_t = tis.time_steps, self.t
        self._past_tissue = False
        try:
            return self._advance(doses, tumour)
        except BaseException as e:
            if self._past_tissue or tis.time_steps != steps0:   # the tissue had stepped: not to be had back
                self.unusable = (f"the step from control step {saved_t} interrupted by {type(e).__name__} after "
                                 f"the tissue had advanced")
                raise
            self.doses, self.conc, self.effects, self.tumour, self._types_key, self._summary, types = saved
            if tis.types is not types:
                tis.types = types
            raise

    def _advance(self, doses, tumour=None):
        """The control step, in its named parts (:meth:`step` restores what they change if interrupted)."""
        cfg = self.cfg
        self._summary = None
        self._dose(doses, tumour)
        self._apply_types()
        reason, err = self._step_tissue()
        self._past_tissue = True   # from here on an interrupted step leaves the env unusable (see step)
        self.t += 1
        if cfg.toxicity is not None:
            self.tox = self.tox * self._tox_decay + self.patient.tox_gain * float(
                self._tox_rate @ self.conc) * cfg.control_interval
        summ = self.summary()
        n = self.tissue.n
        tum = float(summ[1:, 0].sum())
        f = tum / n
        pay = self._payment(summ, f)
        if reason == "running":
            reason = self._end_reason(tum, f, n)
        reward, terminated, truncated = self._settle(reason, pay)
        if cfg.biopsy is not None:
            self._observe_clinic()
        return float(reward), terminated, truncated, reason, err

    def _dose(self, doses, tumour):
        """The step's doses, the tumour's offsets, and the effects the doses give (through the PK, if any)."""
        cfg = self.cfg
        self.doses = np.array(doses, dtype=np.float64)
        if tumour is not None:
            self.tumour = dict(tumour)
        if cfg.pk is not None:
            self.conc = self.conc * self._pk_decay + self.doses
            self.effects = self.conc / (self.conc + cfg.pk.ec50)
        else:
            self.conc = self.doses
            self.effects = self.doses

    def _step_tissue(self):
        """Step the tissue one control interval: ``(reason, error)``, reason "running" unless the tissue
        collapsed (too many or too few cells, or stiffened past the substep bound) or the simulator failed."""
        cfg = self.cfg
        err = None
        reason = "running"
        try:
            # substep: a step above the stability or rate guard is split, up to cfg.max_substeps substeps per
            # mechanics step (MAX_STIFFENING x what a relaxed tissue of the stiffest type needs: the bounded cost
            # of a control step, docs/numerics.md)
            self.tissue.step(cfg.steps_per_control, cfg.dt, substep=True, max_substeps=cfg.max_substeps)
        except SimulationError as e:
            if e.kind in ("too_many", "too_few"):
                reason = "collapse"
            elif e.kind == "budget":   # stiffened within the call past the bound: the tissue is as before it
                reason = "collapse"
                self.collapse_detail = f"the tissue stiffened past the substep bound within the step: {e}"
            else:
                reason, err = "error", str(e)
        except WorkBudgetError as e:
            # the doses are valid; the tissue's geometry has stiffened (cells nearly coincident, e.g. a liquid
            # tumour of small a0 after divisions) past MAX_STIFFENING x the relaxed tissue's substeps: it has lost
            # the integrity the model describes, a collapse of the tissue (charged as a failure), not an error
            reason = "collapse"
            self.collapse_detail = f"the tissue stiffened past the substep bound: {e}"
        return reason, err

    def _payment(self, summ, f):
        """What the step costs: the tumour fraction ``f``, the doses, and where charged the resident loss and
        the fluidity (:class:`~tissue_env.envs.config.RewardWeights`)."""
        cfg = self.cfg
        w = cfg.reward
        pay = w.fraction * f + w.dose * float(sum(th.cost * d for th, d in zip(cfg.therapies, self.doses)))
        if w.resident_loss:
            pay += w.resident_loss * self.resident_loss(summ)
        if w.solidity:
            pay += w.solidity * self.fluidity(summ)
        return pay

    def _end_reason(self, tum, f, n):
        """Why the episode ends after a step the tissue took whole (``tum`` tumour cells, fraction ``f``, ``n``
        cells), or "running"."""
        cfg = self.cfg
        if cfg.toxicity is not None and self.tox > cfg.toxicity.limit:
            return "toxicity"
        if tum == 0:
            return "extinct"
        if f >= cfg.f_max:
            return "fixed"
        if cfg.progression is not None and f >= cfg.progression:
            return "progression"
        if not (cfg.n_bounds[0] * cfg.n0 <= n <= cfg.n_bounds[1] * cfg.n0):
            return "collapse"
        if self.t >= cfg.horizon:
            return "horizon"
        return "running"

    def _settle(self, reason, pay):
        """``(reward, terminated, truncated)`` of a step that paid ``pay`` and ends for ``reason``: a failure
        is charged to the horizon, an extinction gets its bonus; an ended episode is marked so."""
        cfg = self.cfg
        reward = -pay
        if reason in FAILURES or reason == "error":
            # the failure persists to the horizon; so does a numerical one (truncated: the state left what the
            # integrator can follow), so that no policy gains by driving the tissue into it
            reward -= cfg.failure_rate * max(0, cfg.horizon - self.t)
        elif reason == "extinct":
            reward += cfg.reward.extinction
        terminated = reason in FAILURES or reason == "extinct"
        truncated = reason in ("horizon", "error")
        if terminated or truncated:
            self.ended = reason
        return reward, terminated, truncated

    # ------------------------------------------------------------ quantities
    def summary(self):
        if self._summary is None:
            self._summary = self.tissue.type_summary()  # one compiled pass, reused by reward, observation, info
        return self._summary

    def resident_loss(self, summ=None):
        summ = self.summary() if summ is None else summ
        return max(0.0, 1.0 - float(summ[0, 0]) / self.n_res0)

    def fluidity(self, summ=None):
        summ = self.summary() if summ is None else summ
        if summ[0, 0] == 0:
            return 1.0
        return min(1.0, max(0.0, (float(summ[0, 3]) - self.cfg.solidity_q) / 0.05))

    # ----------------------------------------------------------- observation
    def _observe_clinic(self):
        """The marker every step; a biopsy on its schedule; results as they become available."""
        cfg, bio = self.cfg, self.cfg.biopsy
        rng = self._bio_rng
        tis = self.tissue
        summ = self.summary()
        self._marker = float(summ[1:, 0].sum()) / cfg.n0 * math.exp(bio.marker_noise * rng.standard_normal())
        if self.t % bio.every == 0:
            n = tis.n
            idx = rng.choice(n, size=min(bio.cells, n), replace=False)
            ct = tis.cell_types[idx]
            a = tis.areas()[idx] * (1.0 + bio.morphology_noise * rng.standard_normal(len(idx)))
            p = tis.perimeters()[idx] * (1.0 + bio.morphology_noise * rng.standard_normal(len(idx)))
            a = np.maximum(a, 1e-6)
            p = np.maximum(p, 1e-6)
            vals = {}
            for j, tn in enumerate(cfg.type_names):
                sel = ct == j
                if j > 0:
                    vals[f"biopsy_f_{tn}"] = float(sel.mean())
                if sel.any():
                    vals[f"biopsy_area_{tn}"] = float(a[sel].mean())
                    vals[f"biopsy_perim_{tn}"] = float(p[sel].mean())
                    vals[f"biopsy_q_{tn}"] = float((p[sel] / np.sqrt(a[sel])).mean())
            self._pending.append((self.t + bio.delay, self.t, vals))
        self._biopsy_new = False
        while self._pending and self._pending[0][0] <= self.t:
            _, taken, vals = self._pending.pop(0)
            self._biopsy = (taken, vals)
            self._biopsy_new = True

    def vector(self):
        cfg = self.cfg
        out = np.zeros(len(self.layout), dtype=np.float32)
        if cfg.observation == "biopsy":
            ix = self._index
            out[ix["marker"]] = self._marker
            if self._biopsy is None:
                out[ix["biopsy_age"]] = 1.0
            else:
                taken, vals = self._biopsy
                for k, v in vals.items():
                    out[ix[k]] = v
                out[ix["biopsy_age"]] = min(1.0, (self.t - taken) / cfg.horizon)
                out[ix["biopsy_new"]] = float(self._biopsy_new)
        else:
            summ = self.summary()
            n = self.tissue.n
            nt = self._nt
            out[0] = summ[1:, 0].sum() / n
            if nt > 2:
                out[1:nt] = summ[1:, 0] / n
            i = self._i_n
            out[i] = n / cfg.n0
            out[i + 1: i + 1 + 4 * nt] = summ[:, 1:].T.ravel()  # (area_*, perim_*, q_*, pressure_*)
        j = self._i_dose
        out[j: j + self.k] = self.doses
        if self._i_eff is not None:
            out[self._i_eff: self._i_eff + self.k] = self.effects
        if self._i_tox is not None:
            out[self._i_tox] = self.tox / cfg.toxicity.limit
        if cfg.privileged and cfg.variation is not None:
            ix = self._index
            p = self.patient
            if p.variant is not None:
                out[ix[f"variant_{p.variant}"]] = 1.0
            for k, v in p.shifts.items():
                out[ix[f"shift_{k}"]] = v
            for k, v in p.factors.items():
                out[ix[f"factor_{k}"]] = v
            out[ix["tox_gain"]] = p.tox_gain
        out[-1] = min(self.t / cfg.horizon, 1.0)
        if not np.isfinite(out).all():  # cannot happen for a valid tissue; never pass NaN on
            raise SimulationError(f"non-finite observation {out.tolist()} at control step {self.t}", kind="other")
        np.maximum(out, self._lo, out=out)   # clip into the observation space, in place
        return np.minimum(out, self._hi, out=out)

    def labels(self, size):
        """Type of the Voronoi cell under each pixel of a size x size grid (row 0 at the top)."""
        t = self.tissue
        L = t.box
        pos = t.positions
        tree = cKDTree(pos, boxsize=L * (1 + 1e-12))
        g = (np.arange(size) + 0.5) / size
        X, Y = np.meshgrid(g * L[0], g[::-1] * L[1])
        _, idx = tree.query(np.column_stack([X.ravel(), Y.ravel()]))
        return t.cell_types[idx].reshape(size, size), idx.reshape(size, size)

    def image(self):
        cfg = self.cfg
        lab, _ = self.labels(cfg.image_size)
        img = IMAGE_LEVELS[lab]
        return img[None] if cfg.channels_first else img[..., None]

    def frame(self, size=256):
        """RGB picture (H, W, 3) uint8: cells coloured by type, edges dark, a dose bar per therapy at the top."""
        lab, idx = self.labels(size)
        rgb = COLOURS[lab].copy()
        edge = np.zeros((size, size), dtype=bool)
        edge[:, :-1] |= idx[:, :-1] != idx[:, 1:]
        edge[:-1, :] |= idx[:-1, :] != idx[1:, :]
        rgb[edge] = (40, 40, 40)
        bar = np.full((8 * self.k + 4, size, 3), 255, dtype=np.uint8)
        for i, d in enumerate(self.doses):
            bar[2 + 8 * i: 8 + 8 * i, : int(round(d * (size - 1))) + 1] = (60, 160, 60)
        return np.concatenate([bar, rgb], axis=0)

    def info(self, reason, error=None):
        cfg = self.cfg
        t = self.tissue
        st = t.stats_view()
        summ = self.summary()
        out = {"reason": reason, "n": t.n, "f": float(summ[1:, 0].sum() / t.n),
               "sim_time": cfg.warmup + self.t * cfg.control_interval,
               "control_step": self.t, "flips": st["flips"], "rebuilds": st["rebuilds"], "births": st["births"],
               "deaths": st["deaths"], "doses": self.doses.copy()}
        if cfg.n_types > 2:
            out["f_m"] = float(summ[1, 0] / t.n)
            out["f_x"] = float(summ[2, 0] / t.n)
            out["mutations"] = st.get("mutations", 0)
        if cfg.reward.resident_loss or cfg.variation is not None:
            out["resident_loss"] = self.resident_loss(summ)
        if cfg.reward.solidity:
            out["fluidity"] = self.fluidity(summ)
        if cfg.pk is not None:
            out["effects"] = self.effects.copy()
        if cfg.toxicity is not None:
            out["toxicity"] = self.tox / cfg.toxicity.limit
        if cfg.variation is not None:
            out["variant"] = self.patient.variant if self.patient.variant is not None else ""
        # the same keys on every step and at reset (recorders such as Minari's DataCollector store infos as one
        # structure per episode): "end" is "" until the last step, then the reason; "error" is "" unless the
        # simulator failed
        out["end"] = "" if reason == "running" else reason
        out["error"] = "" if error is None else error
        if self.use_tumour:
            out["tumour"] = dict(self.tumour)
        return out
