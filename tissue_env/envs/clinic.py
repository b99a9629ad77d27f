"""The parts of a therapy configuration: therapies and their shifts, the clinic (pharmacokinetics,
toxicity, biopsies, patients' variation, variants) and the reward's weights, each validated on construction.

Validated configuration of the therapy environments.

A :class:`Therapy` shifts one or more parameters of the cells it acts on by
``effect * max_shift`` (mode "add") or multiplies them by
``1 + effect * max_shift`` (mode "scale").  Without pharmacokinetics the
effect is the dose in [0, 1]; with a :class:`PK` it is the saturating
``C / (C + ec50)`` of a drug concentration ``C`` that the doses fill and that
decays between them.  Which cells feel how much of the effect:

- ``acts_on="mutant"`` (default): the drug-sensitive mutant fully, the
  residents by ``1 - selectivity``, a resistant clone by
  ``resistant_response`` (default 0: resistance means the drug does not move it);
- ``acts_on="resident"``: the residents fully, the tumour cells by
  ``1 - selectivity``.

A targeted therapy (``target="a0"``) acts on the mutant only in patients whose
mutant carries that :class:`Variant`; in the others it misses the mutant
(and a resistant clone) and shifts the residents by ``off_target`` of the
full effect (default 1): a pure side effect, which also weakens the
residents against the mutant.  Several therapies acting on one parameter add up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from tissue_env._checks import invalid

from .._checks import finite as _finite  # noqa: F401  (the one field check: tissue_env._checks)
from .._checks import integer as _int  # noqa: F401
from .._checks import real as _real  # noqa: F401
from .._checks import show as _show  # noqa: F401

THERAPY_PARAMS = ("a0", "p0", "gamma", "K", "lam", "r0", "v0", "Dr")


MAX_WEIGHT = 1e6   # every reward weight, failure charge and therapy cost: with MAX_HORIZON steps and at most 8
# therapies the largest payment of an episode (failure charged to the horizon) stays below ~1e19, far from overflow


def _plain(v):
    """A numpy scalar as the Python number (or bool) it holds; anything else as it is.  So ``PK(tau=np.float32(4))``
    stores the float 4.0, and arithmetic with it is the arithmetic of a Python float (NumPy 2 keeps float32 in
    ``1.0 / np.float32(4)``)."""
    if isinstance(v, np.generic):
        if isinstance(v, np.bool_):
            return bool(v)
        if isinstance(v, np.integer):
            return int(v)
        if isinstance(v, np.floating):
            return float(v)
    return v


def _plain_fields(obj):
    """Replace every numpy-scalar field of a frozen dataclass by its Python value (before the checks)."""
    for f in obj.__dataclass_fields__:
        v = getattr(obj, f)
        if isinstance(v, np.generic):
            object.__setattr__(obj, f, _plain(v))


def _range_pair(name, v, lo=-math.inf, hi=math.inf):
    try:
        a, b = v
    except (TypeError, ValueError):
        raise invalid(f"{name}", v, "a pair (low, high)") from None
    a = _finite(f"{name}[0]", a, lo, hi)
    b = _finite(f"{name}[1]", b, lo, hi)
    if a > b:
        raise invalid(f"{name}", v, "low <= high")
    return (float(a), float(b))


@dataclass(frozen=True)
class Shift:
    """One parameter change of a therapy at full effect.

    :param param: the cell-type parameter it changes (one of :data:`THERAPY_PARAMS`).
    :param max_shift: the change at effect 1 (finite).
    :param mode: ``"add"`` (``value + effect * max_shift``) or ``"scale"`` (``value * (1 + effect * max_shift)``).
    :raises ValueError: for an unknown parameter or mode, or a shift that is not finite.
    """

    param: str
    max_shift: float
    mode: str = "add"

    def __post_init__(self):
        _plain_fields(self)
        if self.param not in THERAPY_PARAMS:
            raise invalid("Shift.param", self.param, f"{list(THERAPY_PARAMS)}")
        _finite(f"Shift({self.param}).max_shift", self.max_shift)
        if self.mode not in ("add", "scale"):
            raise invalid(f"Shift({self.param}).mode", self.mode, "['add', 'scale']")

    def apply(self, value, effect):
        """The parameter's value under the shift.

        :param value: the parameter's value without therapy.
        :param effect: the therapy's effect, in [0, 1] (times the type's weight).
        :returns: the shifted value.
        """
        return value + effect * self.max_shift if self.mode == "add" else value * (1.0 + effect * self.max_shift)


@dataclass(frozen=True)
class Therapy:
    """A named therapy.  ``shifts``: a tuple of :class:`Shift`, or a mapping
    ``{param: max_shift}`` (mode "add").  ``selectivity`` in [0, 1]: 1 leaves
    the other population untouched, 0 shifts it as much (see the module note
    for ``acts_on``, ``resistant_response``, ``target`` and
    ``off_target_selectivity``).  ``cost``: reward cost per unit dose per
    control step (times ``RewardWeights.dose``).  ``toxicity``: toxicity
    added per unit concentration (or dose, without PK) per time unit (times
    the patient's sensitivity; see :class:`Toxicity`).

    :param name: the therapy's name (a Python identifier: it names the observation's and the agents' entries).
    :param shifts: its parameter changes at full effect: a tuple of :class:`Shift` or ``{param: max_shift}``.
    :param selectivity: in [0, 1]; 1 leaves the other population untouched, 0 shifts it as much.
    :param cost: reward cost per unit dose per control step (times ``RewardWeights.dose``).
    :param acts_on: the population it targets: ``"mutant"`` or ``"resident"``.
    :param resistant_response: in [0, 1], how much of the effect the resistant clone feels.
    :param target: None, or the name of the :class:`Variant` it acts on (other variants feel ``off_target``).
    :param off_target: in [0, 1], the effect on the residents when the patient's variant is not the target.
    :param toxicity: toxicity added per unit concentration (or dose) per time unit (>= 0).
    :raises ValueError: naming the field, its value and what is allowed.
    """

    name: str
    shifts: tuple = ()
    selectivity: float = 1.0
    cost: float = 0.1
    acts_on: str = "mutant"
    resistant_response: float = 0.0
    target: str | None = None
    off_target: float = 1.0
    toxicity: float = 0.0

    def __post_init__(self):
        _plain_fields(self)
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise invalid("Therapy.name", self.name, "a Python identifier")
        sh = self.shifts
        if hasattr(sh, "items"):
            sh = tuple(Shift(k, v) for k, v in sh.items())
        try:
            sh = tuple(sh)
        except TypeError:
            sh = ()
        if not sh or not all(isinstance(s, Shift) for s in sh):
            raise invalid(f'Therapy({self.name}).shifts', self.shifts,
                          'a non-empty mapping {param: max_shift} or tuple of Shift')
        object.__setattr__(self, "shifts", sh)
        _finite(f"Therapy({self.name}).selectivity", self.selectivity, 0.0, 1.0)
        _finite(f"Therapy({self.name}).cost", self.cost, 0.0, MAX_WEIGHT)
        if self.acts_on not in ("mutant", "resident"):
            raise invalid(f'Therapy({self.name}).acts_on', self.acts_on, "['mutant', 'resident']")
        _finite(f"Therapy({self.name}).resistant_response", self.resistant_response, 0.0, 1.0)
        if self.target is not None and not isinstance(self.target, str):
            raise invalid(f'Therapy({self.name}).target', self.target, 'None or the name of a Variant')
        _finite(f"Therapy({self.name}).off_target", self.off_target, 0.0, 1.0)
        _finite(f"Therapy({self.name}).toxicity", self.toxicity, 0.0)

    def weights(self, variant=None):
        """How much of the effect each type feels.

        :param variant: the patient's variant name, or None.
        :returns: ``(resident, mutant, resistant)`` weights in [0, 1].
        """
        sel = self.selectivity
        if self.target is not None and variant != self.target:
            return (self.off_target, 0.0, 0.0)
        if self.acts_on == "resident":
            return (1.0, 1.0 - sel, 1.0 - sel)
        return (1.0 - sel, 1.0, self.resistant_response)


@dataclass(frozen=True)
class PK:
    """Pharmacokinetics, one compartment per therapy: each control step
    ``C <- C * exp(-control_interval / tau) + dose``; the effect during the
    step is ``C / (C + ec50)`` (after the step's dose), so a dose acts
    partly at once, builds up over about ``tau`` and lingers after the
    last dose.  At a constant dose d the concentration tends to
    ``d / (1 - exp(-control_interval / tau))``.

    :param tau: the concentration's decay time, in (0, 1e4].
    :param ec50: the concentration of half the effect, in (0, 1e4].
    :raises ValueError: for a value out of range.
    """

    tau: float = 5.0
    ec50: float = 1.0

    def __post_init__(self):
        _plain_fields(self)
        _finite("PK.tau", self.tau, 0.0, 1e4, lo_open=True)
        _finite("PK.ec50", self.ec50, 0.0, 1e4, lo_open=True)


@dataclass(frozen=True)
class Toxicity:
    """Toxicity ``T`` accumulates from the concentrations and recovers:
    each control step ``T <- T * exp(-control_interval / tau) + gain *
    sum_i toxicity_i C_i * control_interval`` (``gain``: the patient's
    sensitivity, 1 unless :class:`Variation` draws it).  ``T > limit`` ends
    the episode: dose-limiting toxicity, a failure.

    :param limit: the toxicity that ends the episode, in (0, 1e6].
    :param tau: its recovery time, in (0, 1e4].
    :raises ValueError: for a value out of range.
    """

    limit: float = 1.0
    tau: float = 10.0

    def __post_init__(self):
        _plain_fields(self)
        _finite("Toxicity.limit", self.limit, 0.0, 1e6, lo_open=True)
        _finite("Toxicity.tau", self.tau, 0.0, 1e4, lo_open=True)


@dataclass(frozen=True)
class Biopsy:
    """Partial observation (``observation="biopsy"``): every ``every``
    control steps (the first at reset) a biopsy samples ``cells`` cells
    uniformly; its result, available ``delay`` control steps later, gives
    the fraction of each tumour type among the sampled cells and the mean
    area, perimeter and shape index of each type's sampled cells, each
    cell's value times ``1 + morphology_noise * N(0, 1)``.  Every step the
    agent also sees a total-burden marker, ``(tumour cells / n0) *
    exp(marker_noise * N(0, 1))`` (PSA-like), its own doses, the
    concentrations and the toxicity.  The sampling draws from its own
    generator, so it never changes the tissue's trajectory.

    :param every: control steps between biopsies (>= 1).
    :param cells: cells sampled per biopsy (>= 1, at most ``n0``).
    :param delay: control steps until a result is available (>= 0).
    :param morphology_noise: the relative noise of each sampled cell's area and perimeter, in [0, 1].
    :param marker_noise: the log-normal noise of the burden marker, in [0, 2].
    :raises ValueError: for a value out of range.
    """

    every: int = 5
    cells: int = 30
    delay: int = 0
    morphology_noise: float = 0.05
    marker_noise: float = 0.1

    def __post_init__(self):
        _plain_fields(self)
        _int("Biopsy.every", self.every, 1)
        _int("Biopsy.cells", self.cells, 1)
        _int("Biopsy.delay", self.delay, 0)
        _finite("Biopsy.morphology_noise", self.morphology_noise, 0.0, 1.0)
        _finite("Biopsy.marker_noise", self.marker_noise, 0.0, 2.0)


@dataclass(frozen=True)
class Variant:
    """A mutant phenotype: additive shifts of the mutant's parameters, each
    drawn uniformly from ``{param: (low, high)}`` per patient.

    :param name: the variant's name (a Python identifier).
    :param shifts: ``{param: (low, high)}``, the ranges of the mutant's parameter shifts.
    :param weight: its relative frequency among the variants (> 0).
    :raises ValueError: naming the field, its value and what is allowed.
    """

    name: str
    shifts: object = field(default_factory=dict)
    weight: float = 1.0

    def __post_init__(self):
        _plain_fields(self)
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise invalid("Variant.name", self.name, "a Python identifier")
        if not hasattr(self.shifts, "items"):
            raise invalid(f'Variant({self.name}).shifts', self.shifts, 'a mapping {param: (low, high)}')
        sh = {}
        for p, r in self.shifts.items():
            if p not in THERAPY_PARAMS:
                raise ValueError(f"Variant({self.name}).shifts: parameter {p!r} is invalid; allowed: "
                                 f"{list(THERAPY_PARAMS)}")
            sh[p] = _range_pair(f"Variant({self.name}).shifts[{p!r}]", r)
        object.__setattr__(self, "shifts", MappingProxyType(sh))
        _finite(f"Variant({self.name}).weight", self.weight, 0.0, MAX_WEIGHT, lo_open=True)

    def __reduce__(self):
        return (Variant, (self.name, dict(self.shifts), self.weight))


@dataclass(frozen=True)
class Variation:
    """Patient variation, drawn per episode from the seed: one of
    ``variants`` (by weight) with its shift sizes; a patient factor
    ``1 + U(-spread, spread)`` per parameter in ``params`` that multiplies
    it in every cell type (the patient's tissue); and a toxicity
    sensitivity ``gain`` drawn uniformly from ``toxicity_gain``.

    :param variants: a tuple of :class:`Variant` with unique names (empty: one phenotype).
    :param spread: the half-width of the patient factors, in [0, 0.5].
    :param params: the parameters the patient factors multiply.
    :param toxicity_gain: ``(low, high)`` of the patient's toxicity sensitivity (>= 0).
    :raises ValueError: naming the field, its value and what is allowed.
    """

    variants: tuple = ()
    spread: float = 0.0
    params: tuple = ("a0", "p0")
    toxicity_gain: tuple = (1.0, 1.0)

    def __post_init__(self):
        _plain_fields(self)
        v = tuple(self.variants)
        if not all(isinstance(x, Variant) for x in v):
            raise invalid("Variation.variants", self.variants, "a tuple of Variant")
        if len({x.name for x in v}) != len(v):
            raise ValueError(f"Variation.variants: names {[x.name for x in v]} repeat; allowed: unique names")
        object.__setattr__(self, "variants", v)
        _finite("Variation.spread", self.spread, 0.0, 0.5)
        ps = tuple(self.params)
        bad = [p for p in ps if p not in THERAPY_PARAMS]
        if bad:
            raise ValueError(f"Variation.params: {bad} invalid; allowed: {list(THERAPY_PARAMS)}")
        object.__setattr__(self, "params", ps)
        object.__setattr__(self, "toxicity_gain", _range_pair("Variation.toxicity_gain", self.toxicity_gain, 0.0))


@dataclass(frozen=True)
class RewardWeights:
    """Per control step the agent pays ``fraction * burden + dose * sum_i
    cost_i dose_i + resident_loss * max(0, 1 - N_r / N_r0) + solidity *
    fluidity`` (burden: tumour cells / all cells; N_r0: residents at the
    start; fluidity: ``min(1, max(0, (q_r - solidity_q) / 0.05))`` of the
    residents' mean shape index q_r, i.e. the resident tissue pushed across
    the rigidity transition), and the reward is minus that.  A failure
    (fixation, progression, dose-limiting toxicity, collapse) is charged
    ``failure`` per remaining step up to the horizon (default: the largest
    per-step payment possible), so no policy gains by failing early.
    Extinction of every tumour cell ends the episode with a one-off
    ``extinction`` bonus (the remaining steps cost nothing).  Every weight
    (and ``Therapy.cost``) is at most :data:`MAX_WEIGHT` = 1e6, and the horizon
    at most ``config.MAX_HORIZON``: so every reward, and every return, of an
    accepted configuration is finite (``failure=1e308`` paid -inf).

    :param fraction: the weight of the tumour burden.
    :param dose: the weight of the therapies' costs.
    :param resident_loss: the weight of the residents lost.
    :param solidity: the weight of the residents' fluidity.
    :param extinction: the one-off bonus of an extinction.
    :param failure: the charge per remaining step of a failure (None: the largest per-step payment).
    :raises ValueError: for a weight out of [0, :data:`MAX_WEIGHT`].
    """

    fraction: float = 1.0
    dose: float = 1.0
    resident_loss: float = 0.0
    solidity: float = 0.0
    extinction: float = 0.0
    failure: float | None = None

    def __post_init__(self):
        _plain_fields(self)
        for k in ("fraction", "dose", "resident_loss", "solidity", "extinction"):
            _finite(f"RewardWeights.{k}", getattr(self, k), 0.0, MAX_WEIGHT)
        if self.failure is not None:
            _finite("RewardWeights.failure", self.failure, 0.0, MAX_WEIGHT)


def default_therapies():
    """The default presets' two therapies: one raises the mutant's a0, one lowers its p0 (selectivity 0.9).

    :returns: a tuple of :class:`Therapy`.
    """
    return (Therapy("raise_a0", {"a0": 0.4}, selectivity=0.9, cost=0.05),
            Therapy("lower_p0", {"p0": -0.4}, selectivity=0.9, cost=0.05))
