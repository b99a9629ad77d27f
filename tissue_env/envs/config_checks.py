"""The checks of :class:`~tissue_env.envs.config.TherapyConfig`'s fields, one per group of fields, and of
the corners of its dose box.

:func:`validate_fields` runs the groups in a fixed order (the first error found is the one raised, so a
configuration with several errors always names the same one); each group raises ``ValueError`` naming the
field, its value and what is allowed, and keeps a normalised value where one is needed (``therapies`` and
``n_bounds`` as tuples, ``tumour_shifts`` as a read-only mapping).  :func:`extreme_corners` and
:func:`check_corners` check that every corner of the dose box, for every extreme patient, gives valid cell
types that move less than :data:`MAX_V0_DT` cell spacings per step.
"""
from __future__ import annotations

import math
from types import MappingProxyType

from tissue_env._checks import invalid

from .._checks import choice, flag
from ..sim.params import CellType
from ..sim.scenes import CONVENTIONS
from .clinic import PK, THERAPY_PARAMS, Biopsy, RewardWeights, Therapy, Toxicity, Variation, _finite, _int, _plain
from .patients import SPLITS

OBS_MODES = ("vector", "image", "dict", "biopsy")
ACTION_MODES = ("box", "symmetric", "discrete")
TYPE_NAMES = ("r", "m", "x")      # resident, (drug-sensitive) mutant, resistant mutant: suffixes in observation names
MAX_TYPES = len(TYPE_NAMES)
MAX_N0 = 20_000                   # cells at the start of an episode
MAX_HORIZON = 1_000_000           # control steps of an episode (with clinic.MAX_WEIGHT: every return finite)
MAX_V0_DT = 0.05                  # self-propulsion per mechanics step, in cell spacings (the kept triangulation
# follows moves well below a spacing; v0 * dt = 0.5 stormed with global rebuilds in the warm-up)


def validate_fields(cfg):
    """Check every field of a configuration, group by group (:data:`FIELD_GROUPS`, in that order).

    :param cfg: the :class:`~tissue_env.envs.config.TherapyConfig` being constructed.
    :raises ValueError: for the first field (or pair of fields) that is invalid, naming it and what is allowed.
    """
    for check in FIELD_GROUPS:
        check(cfg)


def _scene(cfg):
    """``n0``, the cell types, the tumour's start (``f0``, ``f_resistant``, ``mutation_rate``), geometry, growth
    law, sampler and convention."""
    from ..sim.tissue import MIN_CELLS

    _int("TherapyConfig.n0", cfg.n0, 2 * MIN_CELLS, MAX_N0)
    for k in ("resident", "mutant"):
        if not isinstance(getattr(cfg, k), CellType):
            raise invalid(f'TherapyConfig.{k}', getattr(cfg, k), 'a CellType')
    if cfg.resistant is not None and not isinstance(cfg.resistant, CellType):
        raise invalid('TherapyConfig.resistant', cfg.resistant, 'None or a CellType')
    _finite("TherapyConfig.f0", cfg.f0, 0.0, 1.0, lo_open=True, hi_open=True)
    if round(cfg.f0 * cfg.n0) < 1:
        raise ValueError(f"TherapyConfig.f0 * n0 = {cfg.f0 * cfg.n0:g} gives no mutant; allowed: >= 0.5")
    if round(cfg.f0 * cfg.n0) > cfg.n0 - 1:
        raise ValueError(f"TherapyConfig.f0 = {cfg.f0!r} with n0 = {cfg.n0}: f0 * n0 = {cfg.f0 * cfg.n0:g} "
                         f"makes every cell a mutant, no resident; allowed: round(f0 * n0) <= n0 - 1 (f0 < "
                         f"{(cfg.n0 - 0.5) / cfg.n0:.6g} at this n0)")
    _finite("TherapyConfig.f_resistant", cfg.f_resistant, 0.0, 1.0, hi_open=True)
    _finite("TherapyConfig.mutation_rate", cfg.mutation_rate, 0.0, 1.0)
    if cfg.resistant is None and (cfg.f_resistant > 0 or cfg.mutation_rate > 0):
        raise ValueError(f"TherapyConfig.f_resistant = {cfg.f_resistant!r}, mutation_rate = "
                         f"{cfg.mutation_rate!r} need a resistant cell type; allowed: 0 without "
                         f"TherapyConfig.resistant")
    if cfg.geometry not in ("droplet", "scattered"):
        raise invalid('TherapyConfig.geometry', cfg.geometry, "['droplet', 'scattered']")
    if cfg.growth_law not in ("area", "pressure"):
        raise invalid('TherapyConfig.growth_law', cfg.growth_law, "['area', 'pressure']")
    choice("TherapyConfig.sampler", cfg.sampler, ("exact", "bernoulli"))
    choice("TherapyConfig.convention", cfg.convention, CONVENTIONS)


def _therapies(cfg):
    """``therapies``: a non-empty tuple of at most 8 :class:`Therapy` with unique names (kept as a tuple)."""
    try:
        th = tuple(cfg.therapies)
    except TypeError:
        th = ()
    if not th or not all(isinstance(t, Therapy) for t in th):
        raise invalid('TherapyConfig.therapies', cfg.therapies, 'a non-empty tuple of Therapy')
    if len({t.name for t in th}) != len(th):
        raise ValueError(f"TherapyConfig.therapies: names {[t.name for t in th]} repeat; allowed: unique names")
    if len(th) > 8:
        raise ValueError(f"TherapyConfig.therapies: {len(th)} given; allowed: at most 8")
    object.__setattr__(cfg, "therapies", th)


def _clock(cfg):
    """``dt``, ``control_interval`` (a whole number of steps), ``horizon``, ``warmup`` and ``warmup_dt_factor``."""
    _finite("TherapyConfig.dt", cfg.dt, 0.0, 0.1, lo_open=True)
    _finite("TherapyConfig.control_interval", cfg.control_interval, cfg.dt, 100.0)
    k = cfg.control_interval / cfg.dt
    if abs(k - round(k)) > 1e-9 * k:
        raise invalid('TherapyConfig.control_interval', cfg.control_interval,
                      f'a whole number of steps dt = {cfg.dt:g}')
    _int("TherapyConfig.horizon", cfg.horizon, 1, MAX_HORIZON)
    _finite("TherapyConfig.warmup", cfg.warmup, 0.0, 1000.0)
    _finite("TherapyConfig.warmup_dt_factor", cfg.warmup_dt_factor, 0.0, 4.0, lo_open=True)
    n_warm = cfg.warmup / cfg.dt_warmup
    if cfg.warmup_dt_factor != 1.0 and cfg.warmup > 0 and abs(n_warm - round(n_warm)) > 1e-6:
        raise ValueError(f"TherapyConfig.warmup = {cfg.warmup!r} is invalid with warmup_dt_factor = "
                         f"{cfg.warmup_dt_factor!r}; allowed: a whole number of warm-up steps of "
                         f"{cfg.dt_warmup:g}")


def _ends(cfg):
    """The ends of an episode: ``f_max``, ``progression`` (each above ``f0``) and ``n_bounds`` (kept as a tuple)."""
    from ..sim.tissue import MIN_CELLS

    _finite("TherapyConfig.f_max", cfg.f_max, 0.0, 1.0, lo_open=True)
    if cfg.f_max <= cfg.f0:   # the pair is wrong: name both (f0 = 0.99 alone is out of range at f_max 0.95)
        raise ValueError(f"TherapyConfig.f0 = {cfg.f0!r} with f_max = {cfg.f_max!r} is invalid: the episode "
                         f"would start fixed; allowed: f0 < f_max")
    if cfg.progression is not None:
        _finite("TherapyConfig.progression", cfg.progression, 0.0, 1.0, lo_open=True)
        if cfg.progression <= cfg.f0:
            raise ValueError(f"TherapyConfig.f0 = {cfg.f0!r} with progression = {cfg.progression!r} is "
                             f"invalid: the episode would start progressed; allowed: f0 < progression")
    try:
        nb = tuple(cfg.n_bounds)
    except TypeError:
        nb = ()
    if len(nb) != 2:
        raise invalid('TherapyConfig.n_bounds', cfg.n_bounds, '(low, high)')
    nb = tuple(_plain(x) for x in nb)
    _finite("TherapyConfig.n_bounds[0]", nb[0], 0.0, 1.0, lo_open=True, hi_open=True)
    _finite("TherapyConfig.n_bounds[1]", nb[1], 1.0, 100.0, lo_open=True)
    if nb[0] * cfg.n0 < MIN_CELLS:
        need = math.ceil(MIN_CELLS / nb[0] - 1e-9)
        raise ValueError(f"TherapyConfig.n0 = {cfg.n0} with n_bounds[0] = {nb[0]:g} lets the tissue shrink to "
                         f"{nb[0] * cfg.n0:g} cells, below the triangulation's minimum {MIN_CELLS}; allowed: "
                         f"n0 >= {need} at this n_bounds[0], or n_bounds[0] >= {MIN_CELLS / cfg.n0:.3g} at "
                         f"this n0")
    object.__setattr__(cfg, "n_bounds", nb)


def _clinic(cfg):
    """``reward``, ``observation``, the clinic's parts (``pk``, ``toxicity``, ``biopsy``, ``variation``) and what
    they need of each other and of the therapies."""
    th = cfg.therapies
    if not isinstance(cfg.reward, RewardWeights):
        raise invalid('TherapyConfig.reward', cfg.reward, 'a RewardWeights')
    choice("TherapyConfig.observation", cfg.observation, OBS_MODES)
    for nm, cls in (("pk", PK), ("toxicity", Toxicity), ("biopsy", Biopsy), ("variation", Variation)):
        v = getattr(cfg, nm)
        if v is not None and not isinstance(v, cls):
            raise invalid(f'TherapyConfig.{nm}', v, f'None or a {cls.__name__}')
    if (cfg.observation == "biopsy") != (cfg.biopsy is not None):
        raise ValueError(f"TherapyConfig.observation = {cfg.observation!r} with biopsy = {cfg.biopsy!r}; "
                         f"allowed: observation 'biopsy' together with a Biopsy, and no Biopsy otherwise")
    if cfg.biopsy is not None and cfg.biopsy.cells > cfg.n0:
        raise invalid('Biopsy.cells', cfg.biopsy.cells, f'1..n0 = {cfg.n0}')
    if any(t.toxicity > 0 for t in th) and cfg.toxicity is None:
        raise ValueError("TherapyConfig: a therapy has toxicity > 0 but TherapyConfig.toxicity is None; allowed: "
                         "a Toxicity (its limit and recovery) or therapies without toxicity")
    names = {v.name for v in cfg.variation.variants} if cfg.variation is not None else set()
    for t in th:
        if t.target is not None and t.target not in names:
            raise invalid(f'Therapy({t.name}).target', t.target, f'one of the variants {sorted(names)}')


def _modes(cfg):
    """``solidity_q``, ``relax``, ``patients``, ``privileged``, the image and the action modes."""
    th = cfg.therapies
    _finite("TherapyConfig.solidity_q", cfg.solidity_q, 3.0, 6.0)
    choice("TherapyConfig.relax", cfg.relax, ("lloyd", "template"))
    if cfg.patients is not None and cfg.patients not in SPLITS:
        raise invalid('TherapyConfig.patients', cfg.patients,
                      f"None (the seed given to reset is the patient) or a split of tissue_env.envs.patients: "
                      f"{sorted(SPLITS)}")
    flag("TherapyConfig.privileged", cfg.privileged)
    if cfg.privileged and cfg.observation not in ("vector", "dict"):
        raise ValueError(f"TherapyConfig.privileged = True with observation = {cfg.observation!r}; allowed: "
                         f"'vector' or 'dict'")
    _int("TherapyConfig.image_size", cfg.image_size, 8, 256)
    flag("TherapyConfig.channels_first", cfg.channels_first)
    choice("TherapyConfig.action", cfg.action, ACTION_MODES)
    _int("TherapyConfig.dose_levels", cfg.dose_levels, 2, 11)
    if cfg.action == "discrete" and cfg.dose_levels ** len(th) > 4096:
        raise ValueError(f"TherapyConfig: dose_levels ** therapies = {cfg.dose_levels ** len(th)} discrete "
                         f"actions; allowed: <= 4096")


def _tumour_shifts(cfg):
    """``tumour_shifts``: a mapping {param: bound >= 0} (kept as a read-only mapping)."""
    ts = cfg.tumour_shifts
    if not hasattr(ts, "items"):
        raise invalid('TherapyConfig.tumour_shifts', ts, 'a mapping {param: bound}')
    for p, b in ts.items():
        if p not in THERAPY_PARAMS:
            raise ValueError(f"TherapyConfig.tumour_shifts: parameter {p!r} is invalid; allowed: "
                             f"{list(THERAPY_PARAMS)}")
        _finite(f"TherapyConfig.tumour_shifts[{p!r}]", b, 0.0)
    object.__setattr__(cfg, "tumour_shifts", MappingProxyType({p: _plain(b) for p, b in ts.items()}))


FIELD_GROUPS = (_scene, _therapies, _clock, _ends, _clinic, _modes, _tumour_shifts)


def extreme_corners(cfg, tumour=False):
    """Corners of the box (each therapy effect 0 or 1, a variant with each of its shifts at an end, each
    patient factor at 1 -+ spread, and with ``tumour`` each of the tumour agent's offsets at -+ its bound)
    that hold, for every cell type and parameter, that parameter's smallest and its largest value over the
    whole box.

    A parameter of one type depends on its own factor, shift and offset only, as ``x (1 + S(e)) + A(e)`` with
    ``x = base * factor + shift`` and S, A linear in the effects ``e`` (the therapies' "scale" and "add"
    shifts): for a fixed x its extremes over the effects take each effect at 1 exactly when that therapy's
    coefficient ``x * scale + add`` has the sign sought, and x's extremes are at the ends of the factor and
    the shift.  So at most 2 x 4 corners per (variant, type, parameter) hold every extreme, instead of the
    2^(therapies + factors + shifts + offsets) corners of the box (17.8 s at 4 therapies and 4 factors).
    Every cell type's check is a range per field, so these corners pass exactly when every corner does.

    :param cfg: the configuration (its fields already checked).
    :param tumour: also take the tumour agent's offsets to their ends.
    :returns: ``[(variant name, {param: shift}, {param: factor}, effects, {param: offset})]``, one per corner.
    """
    var = cfg.variation
    th = cfg.therapies
    spread = var.spread if var is not None else 0.0
    fparams = tuple(var.params) if var is not None and spread else ()
    variants = list(var.variants) if var is not None and var.variants else [None]
    ts = cfg.tumour_shifts
    tum = tuple(ts) if tumour else ()
    base = [cfg.resident, cfg.mutant] + ([cfg.resistant] if cfg.resistant is not None else [])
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


def check_corners(cfg, tumour=False):
    """Every corner of the effect box (and with ``tumour``, of the tumour
    agent's shifts) for every extreme patient gives valid cell types whose
    motility stays within MAX_V0_DT of a cell spacing per step (checked at the corners that hold every
    parameter's extremes: :func:`extreme_corners`).

    :param cfg: the configuration (its fields already checked).
    :param tumour: check the corners of the tumour agent's shifts too.
    :raises ValueError: naming the first corner whose cell types are invalid or move too far per step.
    """
    names = [t.name for t in cfg.therapies]
    for variant, shifts, fac, eff, off in extreme_corners(cfg, tumour):
        where = (f"{'TherapyConfig.tumour_shifts ' + str(off) + ' with ' if tumour else 'TherapyConfig: '}"
                 f"therapy effects {dict(zip(names, eff))}"
                 + (f" for patient (variant {variant!r}, shifts {shifts}, factors {fac})"
                    if variant or fac else ""))
        try:
            types = cfg.cell_types(eff, off, variant=variant, variant_shifts=shifts, factors=fac)
        except ValueError as e:
            raise ValueError(f"{where} give an invalid cell type: {e}") from None
        dtm = max(cfg.dt, cfg.dt_warmup)
        for name, ct in zip(TYPE_NAMES, types):
            if ct.v0 * dtm > MAX_V0_DT:
                raise ValueError(f"{where}: type {name!r} moves v0 * dt = {ct.v0:g} * {dtm:g} = "
                                 f"{ct.v0 * dtm:.3g} cell spacings per step by itself; allowed: <= "
                                 f"{MAX_V0_DT:g} (lower v0, dt or warmup_dt_factor)")

