"""Validated configuration of the therapy environments.

:class:`TherapyConfig` holds the scene (two or three cell types), the
therapies, the clinic (:class:`PK`, :class:`Toxicity`, :class:`Biopsy`,
:class:`Variation` between patients), the control interval, horizon, reward
weights and the observation and action modes.  Every field is checked on
construction, including that every corner of the dose box (each effect 0 or 1,
every variant and patient factor at its bounds, the tumour's shifts at their
bounds) gives valid cell types, and that neither a reset nor a control step
exceeds :data:`WORK_BUDGET` (in a relaxed tissue; a control step whose tissue stiffens takes at most
:attr:`TherapyConfig.max_substeps` substeps per mechanics step, beyond which the episode ends as "collapse").

The parts (therapies, the clinic, reward weights) are in :mod:`.clinic`, the named presets and fidelity
levels in :mod:`.presets`.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from types import MappingProxyType

from ..sim.params import CellType
from ..sim.scenes import CONVENTIONS, resident
from .clinic import (  # noqa: F401  the parts, importable from here as before
    PK,
    THERAPY_PARAMS,
    Biopsy,
    RewardWeights,
    Shift,
    Therapy,
    Toxicity,
    Variant,
    Variation,
    _finite,
    _int,
    _plain,
    _plain_fields,
    _range_pair,
    default_therapies,
)
from .patients import SPLITS

OBS_MODES = ("vector", "image", "dict", "biopsy")
ACTION_MODES = ("box", "symmetric", "discrete")
TYPE_NAMES = ("r", "m", "x")      # resident, (drug-sensitive) mutant, resistant mutant: suffixes in observation names
MAX_TYPES = len(TYPE_NAMES)
MAX_N0 = 20_000                   # cells at the start of an episode
MAX_HORIZON = 1_000_000           # control steps of an episode (with clinic.MAX_WEIGHT: every return finite)
MAX_V0_DT = 0.05                  # self-propulsion per mechanics step, in cell spacings (the kept triangulation
# follows moves well below a spacing; v0 * dt = 0.5 stormed with global rebuilds in the warm-up)
WORK_BUDGET = 2e8                 # cell-steps (cells x mechanics steps, substeps included) per reset or control step
# (about 30 s on one core at the simulator's ~7 M cell-steps/s): a larger configuration is refused at construction
MAX_STIFFENING = 64               # a control step splits each mechanics step into at most this many times the
# substeps the guard asks for in a relaxed tissue of the configuration's stiffest type (TherapyConfig.guard_substeps):
# a tissue whose geometry stiffens past that (cells nearly coincident; docs/numerics.md, "Bounded cost of a
# control step") ends the episode as "collapse", charged as a failure, never as an "error" after seconds of work


@functools.lru_cache(maxsize=256)
def _guard_dt(ct: CellType) -> float:
    """The step-size guard's bound for a relaxed tissue of one type (a 6x6 hexagonal patch)."""
    from ..sim.tissue import Tissue

    return Tissue.hexagonal(6, 6, types=[ct.replace(v0=0.0)]).max_stable_dt()


@dataclass(frozen=True)
class TherapyConfig:
    """Everything an episode depends on (validated, frozen).

    Scene: ``n0`` cells, ``resident`` and ``mutant`` cell types (defaults: the
    paper's solid-like resident p0 = 3.3 and a mutant with a0 = 0.8, which
    invades), optionally a ``resistant`` type making up ``f_resistant`` of
    the initial tumour and arising from dividing mutants with probability
    ``mutation_rate``; a droplet (or "scattered") tumour at fraction ``f0``,
    area- or pressure-coupled growth with the "exact" or "bernoulli"
    sampler, in the "paper" or "cellgpu" convention; ``variation`` between
    patients.  Clinic: ``pk``, ``toxicity``, ``biopsy`` (with
    ``observation="biopsy"``).  Control: the agent sets doses every
    ``control_interval`` time units (``control_interval / dt`` mechanics
    steps), for at most ``horizon`` control steps, after ``warmup`` time
    units of relaxation without growth (at ``warmup_dt_factor`` x dt: the
    warm-up relaxes mechanics only, so it can take longer steps, the guard
    still splitting any that the stiffest type cannot take).  The episode ends when no tumour
    cell is left (extinct), the tumour fraction reaches ``f_max`` (fixed)
    or ``progression`` (progression), the toxicity passes its limit
    (toxicity), or N / n0 leaves ``n_bounds`` (collapse).  ``privileged``
    appends the hidden patient draws to the vector observation (for oracle
    policies).  ``relax``: how reset builds the relaxed tissue: "lloyd" (a
    fresh random tissue, three Lloyd steps: four triangulation builds) or
    "template" (one of ``TEMPLATES`` relaxed tissues per (n0, resident) under one of the
    square's 8 symmetries, each built once per process (three Lloyd steps, then relaxed
    as the resident without motility for 2 time units) with its
    triangulation and copied, the droplet placed at a random point, which
    stands for a random periodic translation: no triangulation build).  :data:`FIDELITY` names validated combinations.
    ``patients``: None (``reset(seed=s)`` plays patient ``s``), or a split of
    :mod:`.patients` ("train", "valid", "test") from which every episode's
    patient is drawn (``reset(seed=s)`` restarts the draws, ``reset()`` takes
    the next one): training on ``patients="train"`` never meets a test patient.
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
    warmup_dt_factor: float = 1.0
    f_max: float = 0.95
    n_bounds: tuple = (0.25, 4.0)
    reward: RewardWeights = field(default_factory=RewardWeights)
    observation: str = "vector"
    image_size: int = 48
    channels_first: bool = True
    action: str = "box"
    dose_levels: int = 3
    tumour_shifts: object = field(default_factory=lambda: {"a0": 0.1})
    resistant: CellType | None = None
    f_resistant: float = 0.0
    mutation_rate: float = 0.0
    pk: PK | None = None
    toxicity: Toxicity | None = None
    biopsy: Biopsy | None = None
    variation: Variation | None = None
    progression: float | None = None
    solidity_q: float = 3.81
    privileged: bool = False
    relax: str = "lloyd"
    patients: str | None = None

    def __post_init__(self):
        from ..sim.tissue import MIN_CELLS

        _plain_fields(self)   # numpy scalars (np.int64 horizon, np.float32 f0) as the Python numbers they hold
        _int("TherapyConfig.n0", self.n0, 2 * MIN_CELLS, MAX_N0)
        for k in ("resident", "mutant"):
            if not isinstance(getattr(self, k), CellType):
                raise ValueError(f"TherapyConfig.{k} = {getattr(self, k)!r} is invalid; allowed: a CellType")
        if self.resistant is not None and not isinstance(self.resistant, CellType):
            raise ValueError(f"TherapyConfig.resistant = {self.resistant!r} is invalid; allowed: None or a CellType")
        _finite("TherapyConfig.f0", self.f0, 0.0, 1.0, lo_open=True, hi_open=True)
        if round(self.f0 * self.n0) < 1:
            raise ValueError(f"TherapyConfig.f0 * n0 = {self.f0 * self.n0:g} gives no mutant; allowed: >= 0.5")
        if round(self.f0 * self.n0) > self.n0 - 1:
            raise ValueError(f"TherapyConfig.f0 = {self.f0!r} with n0 = {self.n0}: f0 * n0 = {self.f0 * self.n0:g} "
                             f"makes every cell a mutant, no resident; allowed: round(f0 * n0) <= n0 - 1 (f0 < "
                             f"{(self.n0 - 0.5) / self.n0:.6g} at this n0)")
        _finite("TherapyConfig.f_resistant", self.f_resistant, 0.0, 1.0, hi_open=True)
        _finite("TherapyConfig.mutation_rate", self.mutation_rate, 0.0, 1.0)
        if self.resistant is None and (self.f_resistant > 0 or self.mutation_rate > 0):
            raise ValueError(f"TherapyConfig.f_resistant = {self.f_resistant!r}, mutation_rate = "
                             f"{self.mutation_rate!r} need a resistant cell type; allowed: 0 without "
                             f"TherapyConfig.resistant")
        if self.geometry not in ("droplet", "scattered"):
            raise ValueError(f"TherapyConfig.geometry = {self.geometry!r} is invalid; allowed: "
                             f"['droplet', 'scattered']")
        if self.growth_law not in ("area", "pressure"):
            raise ValueError(f"TherapyConfig.growth_law = {self.growth_law!r} is invalid; allowed: "
                             f"['area', 'pressure']")
        if self.sampler not in ("exact", "bernoulli"):
            raise ValueError(f"TherapyConfig.sampler = {self.sampler!r} is invalid; allowed: ['exact', 'bernoulli']")
        if self.convention not in CONVENTIONS:
            raise ValueError(f"TherapyConfig.convention = {self.convention!r} is invalid; allowed: {list(CONVENTIONS)}")
        try:
            th = tuple(self.therapies)
        except TypeError:
            th = ()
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
        _int("TherapyConfig.horizon", self.horizon, 1, MAX_HORIZON)
        _finite("TherapyConfig.warmup", self.warmup, 0.0, 1000.0)
        _finite("TherapyConfig.warmup_dt_factor", self.warmup_dt_factor, 0.0, 4.0, lo_open=True)
        n_warm = self.warmup / self.dt_warmup
        if self.warmup_dt_factor != 1.0 and self.warmup > 0 and abs(n_warm - round(n_warm)) > 1e-6:
            raise ValueError(f"TherapyConfig.warmup = {self.warmup!r} is invalid with warmup_dt_factor = "
                             f"{self.warmup_dt_factor!r}; allowed: a whole number of warm-up steps of "
                             f"{self.dt_warmup:g}")
        _finite("TherapyConfig.f_max", self.f_max, 0.0, 1.0, lo_open=True)
        if self.f_max <= self.f0:   # the pair is wrong: name both (f0 = 0.99 alone is out of range at f_max 0.95)
            raise ValueError(f"TherapyConfig.f0 = {self.f0!r} with f_max = {self.f_max!r} is invalid: the episode "
                             f"would start fixed; allowed: f0 < f_max")
        if self.progression is not None:
            _finite("TherapyConfig.progression", self.progression, 0.0, 1.0, lo_open=True)
            if self.progression <= self.f0:
                raise ValueError(f"TherapyConfig.f0 = {self.f0!r} with progression = {self.progression!r} is "
                                 f"invalid: the episode would start progressed; allowed: f0 < progression")
        try:
            nb = tuple(self.n_bounds)
        except TypeError:
            nb = ()
        if len(nb) != 2:
            raise ValueError(f"TherapyConfig.n_bounds = {self.n_bounds!r} is invalid; allowed: (low, high)")
        nb = tuple(_plain(x) for x in nb)
        _finite("TherapyConfig.n_bounds[0]", nb[0], 0.0, 1.0, lo_open=True, hi_open=True)
        _finite("TherapyConfig.n_bounds[1]", nb[1], 1.0, 100.0, lo_open=True)
        if nb[0] * self.n0 < MIN_CELLS:
            need = math.ceil(MIN_CELLS / nb[0] - 1e-9)
            raise ValueError(f"TherapyConfig.n0 = {self.n0} with n_bounds[0] = {nb[0]:g} lets the tissue shrink to "
                             f"{nb[0] * self.n0:g} cells, below the triangulation's minimum {MIN_CELLS}; allowed: "
                             f"n0 >= {need} at this n_bounds[0], or n_bounds[0] >= {MIN_CELLS / self.n0:.3g} at "
                             f"this n0")
        object.__setattr__(self, "n_bounds", nb)
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"TherapyConfig.reward = {self.reward!r} is invalid; allowed: a RewardWeights")
        if self.observation not in OBS_MODES:
            raise ValueError(f"TherapyConfig.observation = {self.observation!r} is invalid; allowed: {list(OBS_MODES)}")
        for nm, cls in (("pk", PK), ("toxicity", Toxicity), ("biopsy", Biopsy), ("variation", Variation)):
            v = getattr(self, nm)
            if v is not None and not isinstance(v, cls):
                raise ValueError(f"TherapyConfig.{nm} = {v!r} is invalid; allowed: None or a {cls.__name__}")
        if (self.observation == "biopsy") != (self.biopsy is not None):
            raise ValueError(f"TherapyConfig.observation = {self.observation!r} with biopsy = {self.biopsy!r}; "
                             f"allowed: observation 'biopsy' together with a Biopsy, and no Biopsy otherwise")
        if self.biopsy is not None and self.biopsy.cells > self.n0:
            raise ValueError(f"Biopsy.cells = {self.biopsy.cells} is invalid; allowed: 1..n0 = {self.n0}")
        if any(t.toxicity > 0 for t in th) and self.toxicity is None:
            raise ValueError("TherapyConfig: a therapy has toxicity > 0 but TherapyConfig.toxicity is None; allowed: "
                             "a Toxicity (its limit and recovery) or therapies without toxicity")
        names = {v.name for v in self.variation.variants} if self.variation is not None else set()
        for t in th:
            if t.target is not None and t.target not in names:
                raise ValueError(f"Therapy({t.name}).target = {t.target!r} is invalid; allowed: one of the "
                                 f"variants {sorted(names)}")
        _finite("TherapyConfig.solidity_q", self.solidity_q, 3.0, 6.0)
        if self.relax not in ("lloyd", "template"):
            raise ValueError(f"TherapyConfig.relax = {self.relax!r} is invalid; allowed: ['lloyd', 'template']")
        if self.patients is not None and self.patients not in SPLITS:
            raise ValueError(f"TherapyConfig.patients = {self.patients!r} is invalid; allowed: None (the seed given "
                             f"to reset is the patient) or a split of tissue_env.envs.patients: {sorted(SPLITS)}")
        if not isinstance(self.privileged, bool):
            raise ValueError(f"TherapyConfig.privileged = {self.privileged!r} is invalid; allowed: True/False")
        if self.privileged and self.observation not in ("vector", "dict"):
            raise ValueError(f"TherapyConfig.privileged = True with observation = {self.observation!r}; allowed: "
                             f"'vector' or 'dict'")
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
        object.__setattr__(self, "tumour_shifts", MappingProxyType({p: _plain(b) for p, b in ts.items()}))
        self._check_corners()
        self._check_work()

    # ----------------------------------------------------------- validation
    def _extreme_corners(self, tumour=False):
        """Corners of the box (each therapy effect 0 or 1, a variant with each of its shifts at an end, each
        patient factor at 1 -+ spread, and with ``tumour`` each of the tumour agent's offsets at -+ its bound)
        that hold, for every cell type and parameter, that parameter's smallest and its largest value over the
        whole box: [(variant name, {param: shift}, {param: factor}, effects, {param: offset})].

        A parameter of one type depends on its own factor, shift and offset only, as ``x (1 + S(e)) + A(e)`` with
        ``x = base * factor + shift`` and S, A linear in the effects ``e`` (the therapies' "scale" and "add"
        shifts): for a fixed x its extremes over the effects take each effect at 1 exactly when that therapy's
        coefficient ``x * scale + add`` has the sign sought, and x's extremes are at the ends of the factor and
        the shift.  So at most 2 x 4 corners per (variant, type, parameter) hold every extreme, instead of the
        2^(therapies + factors + shifts + offsets) corners of the box (17.8 s at 4 therapies and 4 factors).
        Every cell type's check is a range per field, so these corners pass exactly when every corner does."""
        var = self.variation
        th = self.therapies
        spread = var.spread if var is not None else 0.0
        fparams = tuple(var.params) if var is not None and spread else ()
        variants = list(var.variants) if var is not None and var.variants else [None]
        ts = self.tumour_shifts
        tum = tuple(ts) if tumour else ()
        base = [self.resident, self.mutant] + ([self.resistant] if self.resistant is not None else [])
        out = {}
        for v in variants:
            vname = v.name if v is not None else None
            vsh = dict(v.shifts) if v is not None else {}
            wts = [t.weights(vname) for t in th]
            for j, c in enumerate(base):
                for p in THERAPY_PARAMS:
                    ca, cs = [0.0] * len(th), [0.0] * len(th)   # per therapy: this parameter's add and scale
                    for i, t in enumerate(th):
                        if wts[i][j] != 0.0:
                            for sh in t.shifts:
                                if sh.param == p:
                                    if sh.mode == "add":
                                        ca[i] += wts[i][j] * sh.max_shift
                                    else:
                                        cs[i] += wts[i][j] * sh.max_shift
                    facs = (1.0 - spread, 1.0 + spread) if p in fparams else (1.0,)
                    ends = vsh[p] if (j == 1 and p in vsh) else (0.0,)
                    for f in facs:
                        for e in ends:
                            x = getattr(c, p) * f + e
                            for sign in (-1.0, 1.0):
                                eff = tuple(1.0 if sign * (x * cs[i] + ca[i]) > 0 else 0.0 for i in range(len(th)))
                                shifts = {q: (e if (q == p and j == 1) else lo) for q, (lo, _) in vsh.items()}
                                fac = {q: (f if q == p else 1.0 - spread) for q in fparams}
                                off = {q: (sign if (q == p and j == 1) else 1.0) * ts[q] for q in tum}
                                key = (vname, tuple(shifts.items()), tuple(fac.items()), eff, tuple(off.items()))
                                out.setdefault(key, (vname, shifts, fac, eff, off))
        return list(out.values())

    def _check_corners(self, tumour=False):
        """Every corner of the effect box (and with ``tumour``, of the tumour
        agent's shifts) for every extreme patient gives valid cell types whose
        motility stays within MAX_V0_DT of a cell spacing per step (checked at the corners that hold every
        parameter's extremes: :meth:`_extreme_corners`)."""
        names = [t.name for t in self.therapies]
        for variant, shifts, fac, eff, off in self._extreme_corners(tumour):
            where = (f"{'TherapyConfig.tumour_shifts ' + str(off) + ' with ' if tumour else 'TherapyConfig: '}"
                     f"therapy effects {dict(zip(names, eff))}"
                     + (f" for patient (variant {variant!r}, shifts {shifts}, factors {fac})"
                        if variant or fac else ""))
            try:
                types = self.cell_types(eff, off, variant=variant, variant_shifts=shifts, factors=fac)
            except ValueError as e:
                raise ValueError(f"{where} give an invalid cell type: {e}") from None
            dtm = max(self.dt, self.dt_warmup)
            for name, ct in zip(TYPE_NAMES, types):
                if ct.v0 * dtm > MAX_V0_DT:
                    raise ValueError(f"{where}: type {name!r} moves v0 * dt = {ct.v0:g} * {dtm:g} = "
                                     f"{ct.v0 * dtm:.3g} cell spacings per step by itself; allowed: <= "
                                     f"{MAX_V0_DT:g} (lower v0, dt or warmup_dt_factor)")

    def check_tumour_shifts(self):
        """Validate the tumour agent's shift bounds (TherapyParallelEnv(tumour=True) calls this)."""
        self._check_corners(tumour=True)

    def _check_work(self):
        """Refuse a configuration whose reset or control step would exceed WORK_BUDGET cell-steps."""
        cells = self.n0 * self.n_bounds[1]
        steps = {"reset (warm-up)": self.warmup / self.dt_warmup, "control step": self.steps_per_control}
        # substeps the step-size guard will ask for, from the stiffest type of a relaxed tissue over the box: the
        # guard's stiffness of a relaxed (hexagonal, unit-area) tissue grows with K and gamma and is convex in a0
        # and p0 (K |a - a0| and gamma |p - p0| terms), so over the box it is at most the stiffness at the largest
        # K and gamma and an end of a0 and of p0 (each over the extreme corners): an upper bound, 4 types per type
        k = 1
        types = [self.cell_types(eff, variant=variant, variant_shifts=shifts, factors=fac, kernel=True)
                 for variant, shifts, fac, eff, _ in self._extreme_corners()]
        for j in range(self.n_types):
            col = {p: [getattr(ts[j], p) for ts in types] for p in ("K", "gamma", "a0", "p0")}
            for a0 in (min(col["a0"]), max(col["a0"])):
                for p0 in (min(col["p0"]), max(col["p0"])):
                    ct = CellType(K=max(col["K"]), gamma=max(col["gamma"]), a0=a0, p0=p0)
                    k = max(k, math.ceil(max(self.dt, self.dt_warmup) / _guard_dt(ct) - 1e-12))
        from ..sim.tissue import MAX_SUBSTEPS

        if k > MAX_SUBSTEPS:
            raise ValueError(f"TherapyConfig: dt = {self.dt:g} needs {k} substeps per step under the stability "
                             f"guard (stiffest type of a relaxed tissue); allowed: <= tissue.MAX_SUBSTEPS = "
                             f"{MAX_SUBSTEPS} (lower dt, or soften K/gamma)")
        if self.growth_law == "pressure":   # P_h: PH_STEPS steps of n0 residents (cached per resident type)
            from .core import PH_STEPS

            steps["reset (the homeostatic pressure)"] = PH_STEPS
            cells_of = {"reset (the homeostatic pressure)": self.n0}
        else:
            cells_of = {}
        object.__setattr__(self, "_guard_k", k)
        for what, n in steps.items():
            work = cells_of.get(what, cells) * n * k
            if work > WORK_BUDGET:
                raise ValueError(
                    f"TherapyConfig: a {what} would take {work:.3g} cell-steps ({cells_of.get(what, cells):g} cells "
                    f"x {n:g} steps"
                    f"{f' x {k} substeps the stability guard needs at dt = {self.dt:g}' if k > 1 else ''}); "
                    f"allowed: <= WORK_BUDGET = {WORK_BUDGET:.3g} (raise dt, lower n0 or warmup, soften K/gamma, or "
                    f"raise tissue_env.envs.config.WORK_BUDGET)")

    def __reduce__(self):
        # pickles (spawned vector-env workers, Ray) as its fields, rebuilt and re-validated by the constructor;
        # the read-only tumour_shifts view itself cannot be pickled
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        kw["tumour_shifts"] = dict(kw["tumour_shifts"])
        return (_config_from_fields, (kw,))

    # -------------------------------------------------------------- derived
    @property
    def dt_warmup(self) -> float:
        return self.dt * self.warmup_dt_factor

    @property
    def steps_per_control(self) -> int:
        return int(round(self.control_interval / self.dt))

    @property
    def guard_substeps(self) -> int:
        """Substeps per mechanics step the step-size guard asks for in a relaxed tissue of this configuration's
        stiffest type over the dose box and the patients (an upper bound, computed at construction; 1 for every
        task at its reference fidelity)."""
        return self._guard_k

    @property
    def max_substeps(self) -> int:
        """The substeps per mechanics step a control step may take: :data:`MAX_STIFFENING` x
        :attr:`guard_substeps`, at most ``tissue.MAX_SUBSTEPS`` and at most what keeps a control step of
        ``n_bounds[1] * n0`` cells within :data:`WORK_BUDGET` cell-steps (never below :attr:`guard_substeps`,
        which the construction checks against both).  A tissue that needs more ends its episode as "collapse"
        (docs/numerics.md, "Bounded cost of a control step")."""
        from ..sim.tissue import MAX_SUBSTEPS

        per_step = self.n0 * self.n_bounds[1] * self.steps_per_control
        cap = min(MAX_STIFFENING * self._guard_k, MAX_SUBSTEPS, int(WORK_BUDGET // per_step))
        return max(self._guard_k, cap)

    @property
    def n_types(self) -> int:
        return 3 if self.resistant is not None else 2

    @property
    def type_names(self) -> tuple:
        return TYPE_NAMES[: self.n_types]

    @property
    def worst_step(self) -> float:
        """The largest per-step payment (the default failure charge per remaining step)."""
        w = self.reward
        return (w.fraction + w.dose * sum(t.cost for t in self.therapies) + w.resident_loss + w.solidity)

    @property
    def failure_rate(self) -> float:
        return self.worst_step if self.reward.failure is None else self.reward.failure

    def cell_types(self, effects, tumour=None, variant=None, variant_shifts=None, factors=None, kernel=False):
        """The cell types (resident, mutant[, resistant]) under therapy
        ``effects`` (one per therapy, in [0, 1]), the tumour's offsets
        ``{param: shift}`` (mutant only) and a patient (``variant`` name,
        its drawn ``variant_shifts`` of the mutant, patient ``factors`` per
        parameter on every type).  ``kernel=True`` applies the convention
        (cellGPU's K and gamma are twice this project's), as the simulator
        gets them: the one place the convention is applied."""
        base = [self.resident, self.mutant] + ([self.resistant] if self.resistant is not None else [])
        vals = [{p: getattr(c, p) for p in THERAPY_PARAMS} for c in base]
        for d in vals:
            for p, f in (factors or {}).items():
                d[p] *= f
        for p, s in (variant_shifts or {}).items():
            vals[1][p] += s
        v0 = [dict(d) for d in vals]
        for t, e in zip(self.therapies, effects):
            w = t.weights(variant)
            for j in range(len(vals)):
                if w[j] == 0.0:
                    continue
                for s in t.shifts:
                    vals[j][s.param] += s.apply(v0[j][s.param], e * w[j]) - v0[j][s.param]
        for p, v in (tumour or {}).items():
            vals[1][p] += v
        if kernel and self.convention == "cellgpu":   # the same values as doubling the built types' K, gamma
            for d in vals:                            # (x2 is exact), with one CellType built per type
                d["K"] = 2 * d["K"]
                d["gamma"] = 2 * d["gamma"]
        return tuple(c.replace(**d) for c, d in zip(base, vals))


# Fidelity levels: overrides of a task's reference configuration that make an episode cheaper.  "fast"
# doubles dt (the stability bound of these scenes is about 0.04; python -m studies.numerics.work_precision found
# dt = 0.02 matching dt = 0.01 on q, N and s within sampling error), builds resets from relaxed templates
# (copies: no triangulation build) and takes the warm-up's mechanics-only steps at 2 x its dt (0.04, under
# the guard's bound of 0.043-0.045 for these scenes; the guard splits a step a stiffer patient cannot take).
# It keeps the 2 time units of warm-up: with 0.5 the first biopsy of the hidden-phenotype task came before
# the mutants' areas had settled, and its reference policy failed 25 % of patients instead of 2 %
# (results/fidelity.md's history in docs/tasks.md).  "faster" takes dt x 2.5 (0.025, 40 steps per control
# interval) with the same warm-up (1.6 x 0.025 = 0.04).  Both agree with the reference on all four tasks,
# both policies, since the templates are relaxed mechanically once.  Each level is validated on every
# task's own outcomes: python -m studies.tasks.fidelity, results/fidelity.md.  Evaluate at "reference" and say
# so when reporting another level.
FIDELITY = {"reference": {}, "fast": {"dt_factor": 2.0, "relax": "template", "warmup_dt_factor": 2.0},
            "faster": {"dt_factor": 2.5, "relax": "template", "warmup_dt_factor": 1.6}}


class UnknownFieldError(ValueError, TypeError):
    """An unknown TherapyConfig field: a ValueError (bad input) and a TypeError
    (what Python raises for ``TherapyConfig(foo=1)``), so either catch works."""


def check_fields(overrides):
    unknown = sorted(set(overrides) - set(TherapyConfig.__dataclass_fields__))
    if unknown:
        # worded as Python's own TypeError ("got an unexpected keyword argument 'x'"): clients that retry
        # without an option they add themselves (torchrl's GymEnv adds frameskip) look for that phrase
        said = ", ".join(f"an unexpected keyword argument {k!r}" for k in unknown)
        raise UnknownFieldError(f"TherapyConfig.__init__() got {said}: TherapyConfig has no field(s) {unknown}; "
                                f"allowed: {list(TherapyConfig.__dataclass_fields__)}")


def _config_from_fields(kw):
    return TherapyConfig(**kw)
