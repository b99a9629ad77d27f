"""The step-size and rate guards of ``Tissue.step``.

Before a call (and, with ``substep=True``, every ``GUARD_EVERY`` steps within
it), :func:`substeps` decides how many substeps each step needs:

* the displacement bound: ``v0 dt`` above ``MAX_DISP`` mean spacings is refused;
* stability: ``dt`` above ``2 / (mu lambda)``, ``lambda`` the bulk stiffness of
  the current geometry (:func:`stiffness`), is refused, or split into
  substeps with ``substep=True``;
* the event sampler: a largest ``(rb + rd) dt`` above ``RATE_DT_MAX`` warns
  (:class:`RateWarning`), or is split;
* the work budget: more than ``max_substeps`` substeps per step is refused up
  front (``ValueError``), or within a call ``SimulationError(kind="budget")``.

:func:`stiffness` is calibrated by python -m studies.numerics.calibrate_guard.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from tissue_env._checks import invalid

from . import mechanics as mech
from .driver import MAX_DISP
from .dynamics import GUARD_SCALE
from .errors import SimulationError

GUARD_EVERY = 200       # with substep=True, the guard is re-evaluated every this many steps within a call
RATE_DT_MAX = 0.1       # (rb + rd) dt above this warns, or substeps with substep=True
MAX_SUBSTEPS = 1000     # default budget of step(..., substep=True): substeps per step (max_substeps= changes it)


class RateWarning(RuntimeWarning):
    """(rb + rd) dt above RATE_DT_MAX: the event sampler's rates are frozen over too long a step."""


class WorkBudgetError(ValueError):
    """A step call refused up front: it would need more than ``max_substeps`` substeps per step.  A ValueError
    (nothing has changed; the call's arguments are what is refused), of its own class so that a caller (the env)
    can tell it from a programming error."""


class GuardWarning(RuntimeWarning):
    """The geometry stiffened within a call past the bound of the dt it was started with."""


def stiffness(t):
    """(lambda, type) of tissue ``t``: ``GUARD_SCALE`` times the largest over types of the median over that type's
    cells of mechanics.local_stiffness (see Tissue.stiffness)."""
    t._geometry()
    best, arg = mech.bulk_stiffness(*t._records[:2], t._n, t._table, len(t._types))
    return GUARD_SCALE * best, int(arg)


def warn_if_stiffened(t, dt):
    lam, ty = t.stiffness()
    if lam > 0 and dt > 2.0 / (t._mu * lam):
        warnings.warn(f"the geometry stiffened during this call: dt = {dt:g} is now above the step-size guard's "
                      f"bound {2.0 / (t._mu * lam):.3g} (type {ty}); steps were kept stable by refinement and "
                      f"rebuilds ({t._stats['rebuilds']} so far), which is slow: lower dt or pass substep=True",
                      GuardWarning, stacklevel=4)


def substeps(t, dt, substep, budget, n_steps, done):
    """Substeps per step the guards ask for (1 if none), or ValueError (before the call; with ``done`` > 0,
    within it: SimulationError) when that is above ``budget``."""
    max_disp = MAX_DISP
    v0max = t._v0max
    spacing = math.sqrt(t._Lx * t._Ly / t._n)
    if v0max * dt > max_disp * spacing:
        raise ValueError(f"v0 * dt = {v0max:g} * {dt:g} = {v0max * dt:.3g} exceeds {max_disp:g} mean cell "
                         f"spacing ({spacing:.3g}) per step; allowed: dt < {max_disp * spacing / v0max:.3g}")
    lam, ty = t.stiffness()
    dt_max = math.inf if lam <= 0 else 2.0 / (t._mu * lam)
    k = 1
    if dt > dt_max:
        if not substep:
            tp = t._types[ty]
            raise ValueError(
                f"dt = {dt:g} exceeds the stability bound dt_max = 2/(mu*lambda) = {dt_max:.4g} "
                f"(lambda = {lam:.4g} from the current geometry and type {ty}: K = {tp.K:g}, "
                f"gamma = {tp.gamma:g}); lower dt or pass substep=True")
        k = int(math.ceil(dt / dt_max))
    if t.growth is not None:
        rb, rd = t.rates()
        tot = rb + rd
        i = int(np.argmax(tot))
        rdt = float(tot[i]) * dt / k
        if rdt > RATE_DT_MAX:
            if substep:
                k = int(math.ceil(k * rdt / RATE_DT_MAX))
            else:
                warnings.warn(
                    f"rate * dt = {tot[i]:.3g} * {dt / k:g} = {rdt:.3g} at cell {i} exceeds {RATE_DT_MAX:g}: "
                    f"events are sampled with rates frozen over a step, so this step size biases them; "
                    f"lower dt or pass substep=True", RateWarning, stacklevel=4)
    if k > budget:
        msg = (f"dt = {dt:g} needs k = {k} substeps per step (stability bound {dt_max:.4g} from type {ty}"
               f"{', and the birth/death rates' if t.growth is not None else ''}), {k * n_steps:,} for "
               f"n_steps = {n_steps}: above the work budget max_substeps = {budget} per step; lower dt or the "
               f"stiffness, or pass step(..., max_substeps={k}) (default tissue.MAX_SUBSTEPS)")
        if done:
            raise SimulationError(f"step {done} of this call: the geometry stiffened: {msg}; the tissue is as it "
                                  f"was before this call", step=done, bound=f"max_substeps = {budget}",
                                  kind="budget")
        raise WorkBudgetError(msg)
    return k


def hessian_lambda_max(t, iters, eps, seed):
    """Tissue.hessian_lambda_max: power iteration on central differences of the analytic force."""
    n = t._n
    t._geometry()
    base = t._pos[:n].copy()
    use_perim = t._uses[0]
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 2))
    x /= np.linalg.norm(x)
    lam = 0.0

    def force_at(p):
        t._pos[:n] = p
        mech.compute_all(*t._records[:2], n, t._table, t._Lx, t._Ly, use_perim)
        return t._force[:n].copy()

    try:
        for _ in range(iters):
            hx = -(force_at(base + eps * x) - force_at(base - eps * x)) / (2 * eps)
            lam = float(np.sum(hx * x))
            nrm = np.linalg.norm(hx)
            if nrm == 0:
                break
            x = hx / nrm
    finally:
        t._pos[:n] = base
        t._moved()
    return abs(lam)


def step(t, n_steps, dt, substep, max_substeps):
    """Tissue.step (its docstring): check the arguments, refuse a dt the guard does not allow, advance; with
    ``substep`` over many steps re-check the guard every GUARD_EVERY steps and undo the whole call on a blow-up."""
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise invalid("n_steps", n_steps, "an integer >= 0")
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise invalid("dt", dt, "(0, inf), finite")
    if max_substeps is None:
        max_substeps = MAX_SUBSTEPS
    if isinstance(max_substeps, bool) or not isinstance(max_substeps, (int, np.integer)) or max_substeps < 1:
        raise invalid("max_substeps", max_substeps, "an integer >= 1")
    if n_steps == 0:
        return t
    k = substeps(t, dt, substep, int(max_substeps), int(n_steps), 0)  # refuses first
    if not substep or n_steps <= GUARD_EVERY:
        t._advance(int(n_steps) * k, dt / k)
        if not substep:
            warn_if_stiffened(t, dt)
        return t
    # substep=True over many steps: re-check the guard every GUARD_EVERY steps, since the geometry (and so
    # the stiffness) can change within a call; on a blow-up the whole call is undone, as documented
    snap = t._snapshot()
    done = 0
    try:
        while done < n_steps:
            m = min(GUARD_EVERY, int(n_steps) - done)
            if done:
                k = substeps(t, dt, True, int(max_substeps), int(n_steps), done)
            t._advance(m * k, dt / k)
            done += m
    except SimulationError as e:
        if e.kind in ("blowup", "rebuild", "budget", "flips"):
            t._restore(snap)
        raise
    except KeyboardInterrupt:
        t._restore(snap)
        raise
    return t
