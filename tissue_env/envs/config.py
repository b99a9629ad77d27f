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

from ..sim.params import CellType
from ..sim.scenes import resident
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
from .config_checks import (  # noqa: F401  the limits the checks apply, importable from here as before
    ACTION_MODES,
    MAX_HORIZON,
    MAX_N0,
    MAX_TYPES,
    MAX_V0_DT,
    OBS_MODES,
    TYPE_NAMES,
    check_corners,
    extreme_corners,
    validate_fields,
)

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

    :param n0: cells at the start of an episode (at most :data:`MAX_N0`).
    :param resident: the resident :class:`~tissue_env.sim.CellType`.
    :param mutant: the (drug-sensitive) mutant's cell type.
    :param f0: the tumour's initial fraction, in (0, 1) (below ``f_max`` and ``progression``).
    :param geometry: ``"droplet"`` (a central droplet) or ``"scattered"`` tumour cells.
    :param growth_law: ``"area"`` or ``"pressure"``-coupled growth.
    :param sampler: the birth/death sampler: ``"exact"`` or ``"bernoulli"``.
    :param convention: ``"paper"`` or ``"cellgpu"`` (cellGPU's K and gamma are twice this project's).
    :param therapies: a tuple of at most 8 :class:`~tissue_env.envs.Therapy` with unique names.
    :param control_interval: time units between dose decisions (a whole number of ``dt``).
    :param dt: the mechanics step, in (0, 0.1].
    :param horizon: control steps of an episode, at most :data:`MAX_HORIZON`.
    :param warmup: time units of relaxation without growth before the first control step.
    :param warmup_dt_factor: the warm-up's step, in multiples of ``dt``, in (0, 4].
    :param f_max: the tumour fraction that ends the episode as "fixed".
    :param n_bounds: ``(low, high)`` of N / n0 outside which the episode ends as "collapse".
    :param reward: the :class:`~tissue_env.envs.RewardWeights`.
    :param observation: one of :data:`OBS_MODES`: ``"vector"``, ``"image"``, ``"dict"`` or ``"biopsy"``.
    :param image_size: the image observation's side, in pixels (8 to 256).
    :param channels_first: the image's shape (1, S, S) (True) or (S, S, 1).
    :param action: one of :data:`ACTION_MODES`: ``"box"``, ``"symmetric"`` or ``"discrete"``.
    :param dose_levels: dose levels per therapy of the discrete action (2 to 11).
    :param tumour_shifts: ``{param: bound}``, what the adaptive tumour agent may offset (TherapyParallelEnv).
    :param resistant: None, or the resistant clone's cell type.
    :param f_resistant: the resistant fraction of the initial tumour, in [0, 1).
    :param mutation_rate: the probability that a dividing mutant gives a resistant daughter.
    :param pk: None, or the :class:`~tissue_env.envs.PK` of the therapies.
    :param toxicity: None, or the :class:`~tissue_env.envs.Toxicity` (needed by a therapy with toxicity > 0).
    :param biopsy: None, or the :class:`~tissue_env.envs.Biopsy` (with ``observation="biopsy"`` only).
    :param variation: None, or the :class:`~tissue_env.envs.Variation` between patients.
    :param progression: None, or the tumour fraction that ends the episode as "progression".
    :param solidity_q: the residents' shape index above which they count as fluid (3 to 6).
    :param privileged: append the hidden patient draws to the vector observation (oracle policies).
    :param relax: how reset builds the relaxed tissue: ``"lloyd"`` or ``"template"``.
    :param patients: None, or a split of :mod:`tissue_env.envs.patients` the patients are drawn from.
    :raises ValueError: naming the first invalid field (or pair of fields), its value and what is allowed, or a
        corner of the dose box that gives an invalid cell type, or a reset or control step over
        :data:`WORK_BUDGET`.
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
        _plain_fields(self)   # numpy scalars (np.int64 horizon, np.float32 f0) as the Python numbers they hold
        validate_fields(self)   # group by group (config_checks.FIELD_GROUPS): the first invalid one raises
        self._check_corners()
        self._check_work()

    # ----------------------------------------------------------- validation
    def _extreme_corners(self, tumour=False):
        """The corners of the dose box that hold every parameter's extremes (:func:`.config_checks.extreme_corners`)."""
        return extreme_corners(self, tumour)

    def _check_corners(self, tumour=False):
        """Every extreme corner gives valid cell types (:func:`.config_checks.check_corners`)."""
        check_corners(self, tumour)

    def check_tumour_shifts(self):
        """Validate the tumour agent's shift bounds (TherapyParallelEnv(tumour=True) calls this).

        :raises ValueError: naming a corner of the tumour's shifts that gives an invalid cell type.
        """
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
            from .start import PH_STEPS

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
        gets them: the one place the convention is applied.

        :param effects: one effect per therapy, in [0, 1].
        :param tumour: the tumour agent's offsets ``{param: shift}`` of the mutant, or None.
        :param variant: the patient's variant name, or None.
        :param variant_shifts: the variant's drawn shifts of the mutant ``{param: shift}``, or None.
        :param factors: the patient factors ``{param: factor}`` of every type, or None.
        :param kernel: apply the convention, as the simulator gets the types.
        :returns: the tuple of :class:`~tissue_env.sim.CellType`.
        :raises ValueError: when a shifted parameter leaves its allowed range.
        """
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
# interval) with the same warm-up (1.6 x 0.025 = 0.04).  On 100 validation patients, paired (2026-12-24),
# both keep the reference level's ranking of the reference policy and the best constant on all four tasks;
# one return differs (toxicity's reference policy at "faster", +0.18 of -2.74).  Each level is checked on
# every task's own outcomes: python -m studies.tasks.fidelity, results/fidelity.md.  Evaluate at "reference"
# and say so when reporting another level.
FIDELITY = {"reference": {}, "fast": {"dt_factor": 2.0, "relax": "template", "warmup_dt_factor": 2.0},
            "faster": {"dt_factor": 2.5, "relax": "template", "warmup_dt_factor": 1.6}}


class UnknownFieldError(ValueError, TypeError):
    """An unknown TherapyConfig field: a ValueError (bad input) and a TypeError
    (what Python raises for ``TherapyConfig(foo=1)``), so either catch works."""


def check_fields(overrides):
    """Refuse overrides that name no TherapyConfig field.

    :param overrides: the keyword arguments meant for TherapyConfig.
    :raises UnknownFieldError: naming the unknown fields, worded as Python's own TypeError.
    """
    unknown = sorted(set(overrides) - set(TherapyConfig.__dataclass_fields__))
    if unknown:
        # worded as Python's own TypeError ("got an unexpected keyword argument 'x'"): clients that retry
        # without an option they add themselves (torchrl's GymEnv adds frameskip) look for that phrase
        said = ", ".join(f"an unexpected keyword argument {k!r}" for k in unknown)
        raise UnknownFieldError(f"TherapyConfig.__init__() got {said}: TherapyConfig has no field(s) {unknown}; "
                                f"allowed: {list(TherapyConfig.__dataclass_fields__)}")


def _config_from_fields(kw):
    return TherapyConfig(**kw)
