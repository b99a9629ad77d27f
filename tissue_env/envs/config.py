"""Validated configuration of the therapy environments.

A :class:`Therapy` shifts one or more parameters of the mutant by
``dose * max_shift`` (mode "add") or multiplies them by
``1 + dose * max_shift`` (mode "scale"); residents get the same change times
``1 - selectivity``.  Doses are in [0, 1].  Several therapies acting on one
parameter add up.  :class:`TherapyConfig` holds the scene, the therapies, the
control interval, horizon, reward weights and the observation and action
modes; every field is checked on construction, including that every corner of
the dose box (each dose 0 or 1, and the tumour's shifts at their bounds)
gives valid cell types.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from types import MappingProxyType

from ..sim.params import CellType
from ..sim.scenes import CONVENTIONS, resident

THERAPY_PARAMS = ("a0", "p0", "gamma", "K", "lam", "r0", "v0", "Dr")
OBS_MODES = ("vector", "image", "dict")
ACTION_MODES = ("box", "symmetric", "discrete")


def _finite(name, v, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} = {v!r} is invalid; allowed: a finite number in {lb}{lo:g}, {hi:g}{rb}")


def _int(name, v, lo, hi=None):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} = {v!r} is invalid; allowed: an integer {rng}")


@dataclass(frozen=True)
class Shift:
    """One parameter change of a therapy at full dose."""

    param: str
    max_shift: float
    mode: str = "add"

    def __post_init__(self):
        if self.param not in THERAPY_PARAMS:
            raise ValueError(f"Shift.param = {self.param!r} is invalid; allowed: {list(THERAPY_PARAMS)}")
        _finite(f"Shift({self.param}).max_shift", self.max_shift)
        if self.mode not in ("add", "scale"):
            raise ValueError(f"Shift({self.param}).mode = {self.mode!r} is invalid; allowed: ['add', 'scale']")

    def apply(self, value, dose):
        return value + dose * self.max_shift if self.mode == "add" else value * (1.0 + dose * self.max_shift)


@dataclass(frozen=True)
class Therapy:
    """A named therapy.  ``shifts``: a tuple of :class:`Shift`, or a mapping
    ``{param: max_shift}`` (mode "add").  ``selectivity`` in [0, 1]: 1 leaves
    residents untouched, 0 shifts them as much as mutants.  ``cost``: reward
    cost per unit dose per control step (times ``RewardWeights.dose``)."""

    name: str
    shifts: tuple = ()
    selectivity: float = 1.0
    cost: float = 0.1

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise ValueError(f"Therapy.name = {self.name!r} is invalid; allowed: a Python identifier")
        sh = self.shifts
        if hasattr(sh, "items"):
            sh = tuple(Shift(k, v) for k, v in sh.items())
        sh = tuple(sh)
        if not sh or not all(isinstance(s, Shift) for s in sh):
            raise ValueError(f"Therapy({self.name}).shifts = {self.shifts!r} is invalid; allowed: a non-empty "
                             f"mapping {{param: max_shift}} or tuple of Shift")
        object.__setattr__(self, "shifts", sh)
        _finite(f"Therapy({self.name}).selectivity", self.selectivity, 0.0, 1.0)
        _finite(f"Therapy({self.name}).cost", self.cost, 0.0)


@dataclass(frozen=True)
class RewardWeights:
    """reward = -fraction * f - dose * sum_i cost_i dose_i per step;
    + extinction on mutant extinction, - fixation on f >= f_max,
    - collapse when the tissue leaves its cell-number bounds."""

    fraction: float = 1.0
    dose: float = 1.0
    extinction: float = 10.0
    fixation: float = 10.0
    collapse: float = 10.0

    def __post_init__(self):
        for k in ("fraction", "dose", "extinction", "fixation", "collapse"):
            _finite(f"RewardWeights.{k}", getattr(self, k), 0.0)


def default_therapies():
    return (Therapy("raise_a0", {"a0": 0.4}, selectivity=0.9, cost=0.05),
            Therapy("lower_p0", {"p0": -0.4}, selectivity=0.9, cost=0.05))


@dataclass(frozen=True)
class TherapyConfig:
    """Everything an episode depends on (validated, frozen).

    Scene: ``n0`` cells, ``resident`` and ``mutant`` cell types (defaults: the
    paper's solid-like resident p0 = 3.3 and a mutant with a0 = 0.8, which
    invades), a droplet (or "scattered") of mutants at fraction ``f0``, area-
    or pressure-coupled growth with the "exact" or "bernoulli" sampler, in the
    "paper" or "cellgpu" convention.  Control: the agent sets doses every
    ``control_interval`` time units (``control_interval / dt`` mechanics
    steps), for at most ``horizon`` control steps, after ``warmup`` time
    units of relaxation without growth.  The episode ends when f = 0
    (extinct), f >= ``f_max`` (fixed), or N / n0 leaves ``n_bounds``
    (collapse).
    """

    n0: int = 100
    resident: CellType = field(default_factory=lambda: resident("solid"))
    mutant: CellType = field(default_factory=lambda: resident("solid", a0=0.8))
    f0: float = 0.2
    geometry: str = "droplet"
    growth_law: str = "area"
    sampler: str = "exact"
    convention: str = "paper"
    therapies: tuple = field(default_factory=default_therapies)
    control_interval: float = 1.0
    dt: float = 0.01
    horizon: int = 200
    warmup: float = 2.0
    f_max: float = 0.95
    n_bounds: tuple = (0.25, 4.0)
    reward: RewardWeights = field(default_factory=RewardWeights)
    observation: str = "vector"
    image_size: int = 48
    channels_first: bool = True
    action: str = "box"
    dose_levels: int = 3
    tumour_shifts: object = field(default_factory=lambda: {"a0": 0.1})

    def __post_init__(self):
        from ..sim.tissue import MIN_CELLS

        _int("TherapyConfig.n0", self.n0, 2 * MIN_CELLS)
        for k in ("resident", "mutant"):
            if not isinstance(getattr(self, k), CellType):
                raise ValueError(f"TherapyConfig.{k} = {getattr(self, k)!r} is invalid; allowed: a CellType")
        _finite("TherapyConfig.f0", self.f0, 0.0, 1.0, lo_open=True, hi_open=True)
        if round(self.f0 * self.n0) < 1:
            raise ValueError(f"TherapyConfig.f0 * n0 = {self.f0 * self.n0:g} gives no mutant; allowed: >= 0.5")
        if self.geometry not in ("droplet", "scattered"):
            raise ValueError(f"TherapyConfig.geometry = {self.geometry!r} is invalid; allowed: ['droplet', 'scattered']")
        if self.growth_law not in ("area", "pressure"):
            raise ValueError(f"TherapyConfig.growth_law = {self.growth_law!r} is invalid; allowed: ['area', 'pressure']")
        if self.sampler not in ("exact", "bernoulli"):
            raise ValueError(f"TherapyConfig.sampler = {self.sampler!r} is invalid; allowed: ['exact', 'bernoulli']")
        if self.convention not in CONVENTIONS:
            raise ValueError(f"TherapyConfig.convention = {self.convention!r} is invalid; allowed: {list(CONVENTIONS)}")
        th = tuple(self.therapies)
        if not th or not all(isinstance(t, Therapy) for t in th):
            raise ValueError(f"TherapyConfig.therapies = {self.therapies!r} is invalid; allowed: a non-empty "
                             f"tuple of Therapy")
        if len({t.name for t in th}) != len(th):
            raise ValueError(f"TherapyConfig.therapies: names {[t.name for t in th]} repeat; allowed: unique names")
        if len(th) > 8:
            raise ValueError(f"TherapyConfig.therapies: {len(th)} given; allowed: at most 8")
        object.__setattr__(self, "therapies", th)
        _finite("TherapyConfig.dt", self.dt, 0.0, 0.1, lo_open=True)
        _finite("TherapyConfig.control_interval", self.control_interval, self.dt, 100.0)
        k = self.control_interval / self.dt
        if abs(k - round(k)) > 1e-9 * k:
            raise ValueError(f"TherapyConfig.control_interval = {self.control_interval!r} is invalid; allowed: a "
                             f"whole number of steps dt = {self.dt:g}")
        _int("TherapyConfig.horizon", self.horizon, 1)
        _finite("TherapyConfig.warmup", self.warmup, 0.0, 1000.0)
        _finite("TherapyConfig.f_max", self.f_max, self.f0, 1.0, lo_open=True)
        nb = tuple(self.n_bounds)
        if len(nb) != 2:
            raise ValueError(f"TherapyConfig.n_bounds = {self.n_bounds!r} is invalid; allowed: (low, high)")
        _finite("TherapyConfig.n_bounds[0]", nb[0], 0.0, 1.0, lo_open=True, hi_open=True)
        _finite("TherapyConfig.n_bounds[1]", nb[1], 1.0, 100.0, lo_open=True)
        if nb[0] * self.n0 < MIN_CELLS:
            raise ValueError(f"TherapyConfig.n_bounds[0] * n0 = {nb[0] * self.n0:g} is below the triangulation's "
                             f"minimum; allowed: >= {MIN_CELLS}")
        object.__setattr__(self, "n_bounds", nb)
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"TherapyConfig.reward = {self.reward!r} is invalid; allowed: a RewardWeights")
        if self.observation not in OBS_MODES:
            raise ValueError(f"TherapyConfig.observation = {self.observation!r} is invalid; allowed: {list(OBS_MODES)}")
        _int("TherapyConfig.image_size", self.image_size, 8, 256)
        if not isinstance(self.channels_first, bool):
            raise ValueError(f"TherapyConfig.channels_first = {self.channels_first!r} is invalid; allowed: True/False")
        if self.action not in ACTION_MODES:
            raise ValueError(f"TherapyConfig.action = {self.action!r} is invalid; allowed: {list(ACTION_MODES)}")
        _int("TherapyConfig.dose_levels", self.dose_levels, 2, 11)
        if self.action == "discrete" and self.dose_levels ** len(th) > 4096:
            raise ValueError(f"TherapyConfig: dose_levels ** therapies = {self.dose_levels ** len(th)} discrete "
                             f"actions; allowed: <= 4096")
        ts = self.tumour_shifts
        if not hasattr(ts, "items"):
            raise ValueError(f"TherapyConfig.tumour_shifts = {ts!r} is invalid; allowed: a mapping {{param: bound}}")
        for p, b in ts.items():
            if p not in THERAPY_PARAMS:
                raise ValueError(f"TherapyConfig.tumour_shifts: parameter {p!r} is invalid; allowed: "
                                 f"{list(THERAPY_PARAMS)}")
            _finite(f"TherapyConfig.tumour_shifts[{p!r}]", b, 0.0)
        object.__setattr__(self, "tumour_shifts", MappingProxyType(dict(ts)))
        # every corner of the dose box (and of the tumour's shifts) must give valid cell types
        tum = list(ts)
        for doses in itertools.product((0.0, 1.0), repeat=len(th)):
            for signs in itertools.product((-1.0, 1.0), repeat=len(tum)) if tum else [()]:
                try:
                    self.cell_types(doses, dict(zip(tum, (s * ts[p] for s, p in zip(signs, tum)))))
                except ValueError as e:
                    raise ValueError(f"TherapyConfig.therapies: doses {dict(zip([t.name for t in th], doses))} "
                                     f"(tumour shifts {dict(zip(tum, signs))}) give an invalid cell type: {e}") from None

    def __reduce__(self):
        # pickles (spawned vector-env workers, Ray) as its fields, rebuilt and re-validated by the constructor;
        # the read-only tumour_shifts view itself cannot be pickled
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        kw["tumour_shifts"] = dict(kw["tumour_shifts"])
        return (_config_from_fields, (kw,))

    @property
    def steps_per_control(self) -> int:
        return int(round(self.control_interval / self.dt))

    def cell_types(self, doses, tumour=None):
        """(resident, mutant) under ``doses`` (one per therapy) and the
        tumour's phenotype offsets ``{param: shift}`` (mutant only)."""
        r = {p: getattr(self.resident, p) for p in THERAPY_PARAMS}
        m = {p: getattr(self.mutant, p) for p in THERAPY_PARAMS}
        r0, m0 = dict(r), dict(m)
        for t, d in zip(self.therapies, doses):
            for s in t.shifts:
                m[s.param] += s.apply(m0[s.param], d) - m0[s.param]
                r[s.param] += s.apply(r0[s.param], d * (1.0 - t.selectivity)) - r0[s.param]
        for p, v in (tumour or {}).items():
            m[p] += v
        return self.resident.replace(**r), self.mutant.replace(**m)


def _presets():
    return {
        "default": {},
        "symmetric": {"action": "symmetric"},
        "discrete": {"action": "discrete"},
        "image": {"observation": "dict", "action": "symmetric"},  # image + vector: CNN policies and scripted agents
        "liquid": {"resident": resident("liquid"), "mutant": resident("liquid", a0=0.8)},
        # small and quick, for smoke tests and tutorials: one helpful and one harmful therapy, so that a
        # learner has to find out which is which (an untrained policy doses both by half)
        "easy": {"n0": 40, "f0": 0.25, "horizon": 40, "warmup": 1.0, "action": "symmetric",
                 "therapies": (Therapy("raise_a0", {"a0": 0.5}, selectivity=1.0, cost=0.02),
                               Therapy("feed_mutant", {"a0": -0.3}, selectivity=1.0, cost=0.02))},
    }


PRESETS = tuple(_presets())


def preset(name="default", **overrides) -> TherapyConfig:
    """The named preset (see ``PRESETS``) with ``overrides`` applied."""
    p = _presets()
    if name not in p:
        raise ValueError(f"preset = {name!r} is invalid; allowed: {list(p)}")
    unknown = sorted(set(overrides) - set(TherapyConfig.__dataclass_fields__))
    if unknown:
        raise ValueError(f"TherapyConfig has no field(s) {unknown}; allowed: {list(TherapyConfig.__dataclass_fields__)}")
    return TherapyConfig(**{**p[name], **overrides})


def _config_from_fields(kw):
    return TherapyConfig(**kw)
