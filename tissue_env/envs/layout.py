"""The observation vector, described once: :func:`obs_fields` gives, for any
configuration (two or three cell types, with or without PK, toxicity, biopsy
or privileged information), the ordered fields with their bounds; the env
builds the vector from it, its space from the bounds, and agents find an
entry by name (``layout.index["q_r"]``).

Type suffixes: ``r`` resident, ``m`` (drug-sensitive) mutant, ``x`` resistant
mutant.  "Tumour" means every non-resident cell.

``observation="vector"`` (exact, every control step):

- ``f``: tumour fraction; with a resistant type also ``f_m``, ``f_x``
- ``n_over_n0``: N / n0
- ``area_<t>``, ``perim_<t>``, ``q_<t>`` (shape index p / sqrt(a)),
  ``pressure_<t>`` (-K (a - a0) - gamma p (p - p0) / (2 a)): per-type means,
  0 for an absent type
- ``dose_<therapy>``: the last doses
- ``effect_<therapy>`` with PK: ``C / (C + ec50)``
- ``toxicity`` with a Toxicity: T / limit
- privileged (oracle) only: ``variant_<name>`` one-hot and ``shift_<param>``
  of the drawn mutant phenotype, ``factor_<param>`` of the patient, ``tox_gain``
- ``time_fraction``: control step / horizon

``observation="biopsy"``: ``marker`` (noisy tumour cells / n0), then from
the latest available biopsy ``biopsy_f_<t>`` per tumour type,
``biopsy_area_<t>``, ``biopsy_perim_<t>``, ``biopsy_q_<t>`` per type (0 where
no cell of the type was sampled), ``biopsy_age`` (control steps since it was
taken / horizon, 1 before the first result), ``biopsy_new`` (1 on the step a
result arrives), then doses, effects, toxicity and time as above.

For the two-type presets without PK this is the layout the envs have always
had (f, n_over_n0, area_r, area_m, perim_r, perim_m, q_r, q_m, pressure_r,
pressure_m, doses, time_fraction).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BIG = 1e6
STATS = ("area", "perim", "q", "pressure")


@dataclass(frozen=True)
class ObsLayout:
    names: tuple
    low: np.ndarray
    high: np.ndarray

    @property
    def index(self) -> dict:
        return {n: i for i, n in enumerate(self.names)}

    def __len__(self):
        return len(self.names)


def obs_fields(cfg):
    """[(name, low, high)] in order; see the module note."""
    types = cfg.type_names
    tumour = types[1:]
    out = []
    if cfg.observation == "biopsy":
        out.append(("marker", 0.0, cfg.n_bounds[1] * 10.0))
        out += [(f"biopsy_f_{t}", 0.0, 1.0) for t in tumour]
        for st in STATS[:3]:
            out += [(f"biopsy_{st}_{t}", 0.0, BIG) for t in types]
        out += [("biopsy_age", 0.0, 1.0), ("biopsy_new", 0.0, 1.0)]
    else:
        out.append(("f", 0.0, 1.0))
        if len(tumour) > 1:
            out += [(f"f_{t}", 0.0, 1.0) for t in tumour]
        out.append(("n_over_n0", 0.0, cfg.n_bounds[1] + 1.0))
        for st in STATS:
            lo = -BIG if st == "pressure" else 0.0
            out += [(f"{st}_{t}", lo, BIG) for t in types]
    out += [(f"dose_{t.name}", 0.0, 1.0) for t in cfg.therapies]
    if cfg.pk is not None:
        out += [(f"effect_{t.name}", 0.0, 1.0) for t in cfg.therapies]
    if cfg.toxicity is not None:
        out.append(("toxicity", 0.0, 2.0))
    if cfg.privileged:
        out += privileged_fields(cfg)
    out.append(("time_fraction", 0.0, 1.0))
    return out


def privileged_fields(cfg):
    var = cfg.variation
    if var is None:
        return []
    out = [(f"variant_{v.name}", 0.0, 1.0) for v in var.variants]
    params = sorted({p for v in var.variants for p in v.shifts})
    out += [(f"shift_{p}", -BIG, BIG) for p in params]
    out += [(f"factor_{p}", 0.0, 2.0) for p in var.params] if var.spread else []
    out.append(("tox_gain", 0.0, BIG))
    return out


def obs_layout(cfg) -> ObsLayout:
    f = obs_fields(cfg)
    return ObsLayout(tuple(n for n, _, _ in f), np.array([lo for _, lo, _ in f], np.float32),
                     np.array([hi for _, _, hi in f], np.float32))
