"""How an episode's tissue starts: built at random and relaxed by Lloyd steps, or copied from one of a few
relaxed templates kept per process (``TherapyConfig(relax="template")``), with the tumour placed in it; and
the homeostatic pressure of the pressure-coupled growth law, cached per process."""
from __future__ import annotations

import math

import numpy as np

from ..sim.scenes import HomogeneousGrowth, central_droplet
from ..sim.tissue import Tissue


def build_tissue(cfg, types, seed, prng, resident0):
    """The episode's tissue before its warm-up: relaxed by Lloyd steps or copied from a template (``cfg.relax``),
    the tumour a droplet or scattered (``cfg.geometry``), a resistant fraction of it picked at random.

    :param cfg: the episode's configuration.
    :param types: the cell types (resident, mutant[, resistant]) as the simulator gets them.
    :param seed: the tissue's seed.
    :param prng: the patient's generator (templates, the scattered tumour and the resistant cells draw from it).
    :param resident0: the resident without therapy or patient (what templates relax as).
    :returns: the :class:`~tissue_env.sim.Tissue`, its cell types set.
    """
    if cfg.relax == "template":
        tis, center = _template_tissue(cfg.n0, types, prng, resident0)
        tis.reseed(seed, angles=prng.uniform(0, 2 * math.pi, cfg.n0))
        ct = np.zeros(cfg.n0, dtype=np.int64)
        if cfg.geometry == "scattered":
            tum = prng.choice(cfg.n0, size=int(round(cfg.f0 * cfg.n0)), replace=False)
        else:
            tum = central_droplet(tis, int(round(cfg.f0 * cfg.n0)), center=center)
        ct[tum] = 1
    elif cfg.geometry == "scattered":
        tis = Tissue.random(cfg.n0, types=types, fractions=[1 - cfg.f0, cfg.f0] + [0.0] * (len(types) - 2),
                            seed=seed)
        tum = np.flatnonzero(tis.cell_types == 1)
        ct = tis.cell_types.copy()
    else:
        tis = Tissue.random(cfg.n0, types=types, seed=seed)
        ct = np.zeros(cfg.n0, dtype=np.int64)
        tum = central_droplet(tis, int(round(cfg.f0 * cfg.n0)))
        ct[tum] = 1
    if cfg.resistant is not None and cfg.f_resistant > 0:
        nres = max(1, int(round(cfg.f_resistant * len(tum))))
        ct[prng.choice(tum, size=min(nres, len(tum)), replace=False)] = 2
    tis.cell_types = ct
    return tis



def homeostatic_pressure_of(cfg, res_type):
    """P_h of the pressure law: the time-averaged pressure of a homogeneous tissue of ``cfg.n0`` residents
    (cached per (n0, resident type, dt) in this process).

    :param cfg: the episode's configuration.
    :param res_type: the resident's cell type as the simulator gets it.
    :returns: the homeostatic pressure.
    """
    from ..sim.growth import homeostatic_pressure

    key = (cfg.n0, res_type, cfg.dt)     # P_h of the resident at n0: a property of the scene, cached
    ph = _PH_CACHE.get(key)
    if ph is None:
        hom = HomogeneousGrowth(n0=cfg.n0, cell=res_type)
        ph = homeostatic_pressure(hom.build(seed=PH_SEED), n_steps=PH_STEPS, dt=cfg.dt)
        _PH_CACHE[key] = ph
    return ph



# P_h of the pressure law, per (n0, resident type, dt): the time-averaged pressure of a homogeneous tissue of
# n0 residents (PH_STEPS steps from the build of seed PH_SEED); in memory, per process (so never older than
# the code that computed it)
PH_SEED, PH_STEPS = 0, 1000
_PH_CACHE: dict = {}
TEMPLATES = 16          # relaxed tissues kept per (n0, resident) for relax="template"
TEMPLATE_RELAX = (100, 0.02)   # steps and dt of a template's mechanical relaxation (2 time units, no motility)
_TEMPLATES: dict = {}


def _template_tissue(n0, types, rng, resident):
    """(tissue, droplet centre): a copy of one of TEMPLATES relaxed tissues per (n0, ``resident``) (each built on
    first use: a random tissue after three Lloyd steps, as relax="lloyd" builds, under one of the square's 8
    symmetries, relaxed mechanically as a tissue of the config's ``resident`` without motility for
    TEMPLATE_RELAX, then kept with its triangulation, so a reset builds none), with ``types``, and the centre of
    the droplet: a random point, which stands for a random periodic translation of the tissue (the droplet
    placed at the centre of the translated tissue is the same set of cells).  So the seed picks among 16 x 8 x
    a continuum of starts.  The relaxation lets the episode's warm-up take its steps whole (an unrelaxed
    Lloyd start is stiffer than the warm-up's dt allows: the guard split it in two for most seeds)."""
    key = (n0, len(types), resident)
    pool = _TEMPLATES.get(key)
    if pool is None:
        pool = _TEMPLATES[key] = [None] * (TEMPLATES * 8)
    i, sym = int(rng.integers(TEMPLATES)), int(rng.integers(8))
    L = math.sqrt(n0)
    shift = rng.uniform(0, L, 2)
    j = 8 * i + sym
    if pool[j] is None:
        base = _TEMPLATE_POSITIONS.get(n0)
        if base is None:
            base = _TEMPLATE_POSITIONS[n0] = [Tissue.random(n0, seed=987_654 + k).positions
                                              for k in range(TEMPLATES)]
        xy = base[i].copy()
        if sym & 1:
            xy[:, 0] = L - xy[:, 0]
        if sym & 2:
            xy[:, 1] = L - xy[:, 1]
        if sym & 4:
            xy = xy[:, ::-1].copy()
        xy %= L
        xy[xy >= L] = 0.0
        rel = Tissue.from_positions(xy, L, types=[resident.replace(v0=0.0)])
        rel.step(TEMPLATE_RELAX[0], TEMPLATE_RELAX[1], substep=True)
        pool[j] = Tissue.from_positions(rel.positions, L, types=types)
    t = pool[j].copy()
    t.types = types
    return t, (L / 2 - shift) % L


_TEMPLATE_POSITIONS: dict = {}
