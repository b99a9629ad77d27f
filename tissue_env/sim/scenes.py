"""Scenes: validated, frozen descriptions of a simulation that build a
:class:`Tissue` with only the components they need.

- :class:`HomogeneousGrowth`: one cell type, birth and death on.
- :class:`Invasion`: resident + mutant (a droplet at the box centre, or
  scattered), birth and death on.
- :class:`NoGrowthMixture`: resident + mutant at a given fraction, no growth
  code constructed at all.

Presets follow the paper: resident ``a0 = 1, K = 1, gamma = 1, v0 = 0.05,
Dr = 1, lam = 1, r0 = 0``, ``dt = 0.01``; solid-like ``p0 = 3.3`` (Fig. 5:
3.63), liquid-like ``p0 = 4.0``.  ``convention="paper"`` takes K and gamma as
written (energy with 1/2); ``convention="cellgpu"`` doubles them, since the
paper ran cellGPU, whose energy has no 1/2 (its K = 1 is K = 2 here).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from tissue_env._checks import invalid

from .errors import SimulationError
from .growth import Growth
from .params import CellType
from .tissue import MIN_CELLS, Tissue

CONVENTIONS = ("paper", "cellgpu")
PHASES = {"solid": 3.3, "fig5": 3.63, "liquid": 4.0}
DT = 0.01


def resident(phase: str = "solid", **changes: float) -> CellType:
    """The paper's resident cell type for a phase ("solid", "fig5", "liquid")."""
    if phase not in PHASES:
        raise invalid("phase", phase, f"{sorted(PHASES)}")
    base = CellType(a0=1.0, p0=PHASES[phase], K=1.0, gamma=1.0, v0=0.05, Dr=1.0, lam=1.0, r0=0.0, beta=0.0)
    return base.replace(**changes) if changes else base


def _convert(ct: CellType, convention: str) -> CellType:
    if convention not in CONVENTIONS:
        raise invalid("convention", convention, f"{list(CONVENTIONS)}")
    return ct if convention == "paper" else ct.replace(K=2 * ct.K, gamma=2 * ct.gamma)


def _check_n0(n0):
    if isinstance(n0, bool) or not isinstance(n0, (int, np.integer)) or n0 < MIN_CELLS:
        raise invalid("n0", n0, f"an integer >= {MIN_CELLS}")


def _check_fraction(name, f):
    if not (isinstance(f, (int, float)) and 0.0 < f < 1.0):
        raise invalid(f"{name}", f, "(0, 1)")


@dataclass(frozen=True)
class HomogeneousGrowth:
    n0: int = 1024
    cell: CellType = field(default_factory=resident)
    growth: Growth = field(default_factory=Growth)
    convention: str = "paper"

    def __post_init__(self) -> None:
        _check_n0(self.n0)
        _convert(self.cell, self.convention)

    def build(self, seed: int = 0) -> Tissue:
        t = Tissue.random(self.n0, types=[_convert(self.cell, self.convention)], seed=seed)
        t.growth = self.growth
        return t


@dataclass(frozen=True)
class NoGrowthMixture:
    n0: int = 1024
    resident: CellType = field(default_factory=resident)
    mutant: CellType = field(default_factory=lambda: resident(a0=0.9))
    fraction: float = 0.5
    convention: str = "paper"

    def __post_init__(self) -> None:
        _check_n0(self.n0)
        _check_fraction("fraction", self.fraction)
        _convert(self.resident, self.convention)

    def build(self, seed: int = 0) -> Tissue:
        types = [_convert(self.resident, self.convention), _convert(self.mutant, self.convention)]
        return Tissue.random(self.n0, types=types, fractions=[1 - self.fraction, self.fraction], seed=seed)


@dataclass(frozen=True)
class Invasion:
    n0: int = 1024
    resident: CellType = field(default_factory=resident)
    mutant: CellType = field(default_factory=lambda: resident(a0=0.9))
    f0: float = 0.1
    geometry: str = "droplet"
    growth: Growth = field(default_factory=Growth)
    convention: str = "paper"

    def __post_init__(self) -> None:
        _check_n0(self.n0)
        _check_fraction("f0", self.f0)
        if self.geometry not in ("droplet", "scattered"):
            raise invalid("geometry", self.geometry, "['droplet', 'scattered']")
        if round(self.f0 * self.n0) < 1:
            raise ValueError(f"f0 * n0 = {self.f0 * self.n0:g} gives no mutant cell; allowed: f0 * n0 >= 0.5")
        _convert(self.resident, self.convention)

    def build(self, seed: int = 0) -> Tissue:
        types = [_convert(self.resident, self.convention), _convert(self.mutant, self.convention)]
        if self.geometry == "scattered":
            t = Tissue.random(self.n0, types=types, fractions=[1 - self.f0, self.f0], seed=seed)
        else:
            t = Tissue.random(self.n0, types=types, seed=seed)
            ct = np.zeros(self.n0, dtype=np.int64)
            ct[central_droplet(t, int(round(self.f0 * self.n0)))] = 1
            t.cell_types = ct
        t.growth = self.growth
        return t


def central_droplet(tissue: Tissue, m: int, center: ArrayLike | None = None) -> np.ndarray:
    """Indices of the ``m`` cells nearest the box centre (ties by index): a
    droplet.  With ``center``: nearest that point, by periodic (minimum
    image) distance, so a droplet anywhere is the central droplet of the
    tissue translated to put ``center`` in the middle."""
    if center is None:
        d = tissue.positions - tissue.box / 2
    else:
        box = tissue.box
        d = tissue.positions - np.asarray(center, dtype=np.float64)
        d -= box * np.round(d / box)
    return np.argsort(np.hypot(d[:, 0], d[:, 1]), kind="stable")[:m]


def run_invasion(tissue: Tissue, t_end: float, every: float = 1.0, dt: float = DT, mutant: int = 1,
                 failed_state: str | os.PathLike | None = None, substep: bool = True) -> dict:
    """Run an invasion until ``t_end`` (time units) or until the mutant is
    extinct or fixed, recording every ``every`` time units.

    Returns a dict of arrays ``t, f, n, area_r, area_m, perim_r, perim_m``
    (per-type means; NaN where a type is absent), ``substeps`` (steps the
    stability guard or the rate guard split; see :meth:`Tissue.step`, whose
    ``substep`` this passes on) and ``end``: "horizon",
    "extinct", "fixed" or "error" (then ``error`` holds the message and, if
    ``failed_state`` is a path, the tissue is saved there).
    """
    k = int(round(every / dt))
    if k < 1 or not math.isfinite(t_end) or t_end <= 0:
        raise ValueError(f"every = {every!r}, t_end = {t_end!r} are invalid; allowed: every >= dt, t_end > 0")
    rec = {key: [] for key in ("t", "f", "n", "area_r", "area_m", "perim_r", "perim_m")}

    t0 = tissue.time_steps * dt

    def record(i):
        ct, a, p = tissue.cell_types, tissue.areas(), tissue.perimeters()
        m = ct == mutant
        rec["t"].append(t0 + i * k * dt)
        rec["f"].append(float(m.mean()))
        rec["n"].append(tissue.n)
        for name, sel in (("r", ~m), ("m", m)):
            rec[f"area_{name}"].append(float(a[sel].mean()) if sel.any() else math.nan)
            rec[f"perim_{name}"].append(float(p[sel].mean()) if sel.any() else math.nan)

    record(0)
    end, err = "horizon", None
    steps0 = tissue.time_steps
    for i in range(1, int(round(t_end / every)) + 1):
        try:
            tissue.step(k, dt, substep=substep)
        except SimulationError as e:
            end, err = "error", str(e)
            if failed_state is not None:
                tissue.save(failed_state)
            break
        record(i)
        if rec["f"][-1] == 0.0:
            end = "extinct"
            break
        if rec["f"][-1] == 1.0:
            end = "fixed"
            break
    out = {key: np.array(v) for key, v in rec.items()}
    out["substeps"] = int(tissue.time_steps - steps0 - (len(rec["t"]) - 1) * k)
    out["end"] = end
    if err is not None:
        out["error"] = err
    return out
