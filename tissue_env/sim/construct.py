"""Building a tissue's starting state: checked positions and types, random
hard-core starts, hexagonal lattices, and Lloyd relaxation.

``Tissue.__init__`` / ``Tissue.random`` / ``Tissue.hexagonal`` call these; every
check raises ``ValueError`` naming the field, its value and what is allowed,
before any state exists.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from tissue_env._checks import invalid

from . import mechanics as mech
from .params import CellType, pack_types
from .rng import key_from_seed

MIN_CELLS = 8           # fewest cells accepted (tests/test_triangulation.py builds and runs it)
MIN_SEPARATION = 1e-5   # in mean cell spacings sqrt(box area / n): closer pairs repel harder than 1024
                        # substeps resolve (studies.numerics.stability: 1e-6 blew up in 1 of 3 starts, 1e-5 never)


def real_array(name, x):
    """``x`` as a float64 array, refusing what is not real numbers (complex, strings, objects, None)."""
    raw = np.asarray(x)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers; got dtype {raw.dtype}; allowed: int or float values")
    return raw.astype(np.float64)


def box_pair(box):
    try:
        b = np.atleast_1d(real_array("box", box))
    except ValueError as e:
        raise ValueError(f"box = {box!r} is invalid: {e}") from None
    if b.shape == (1,):
        b = np.array([b[0], b[0]])
    if b.shape != (2,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise invalid("box", box, "a positive finite side L or a pair (Lx, Ly)")
    return float(b[0]), float(b[1])


def morton_order(xy, Lx, Ly):
    """Order points along a Z curve (locality for the kernels)."""
    q = np.empty((len(xy), 2), dtype=np.uint64)
    q[:, 0] = np.clip(xy[:, 0] / Lx * 65535, 0, 65535).astype(np.uint64)
    q[:, 1] = np.clip(xy[:, 1] / Ly * 65535, 0, 65535).astype(np.uint64)
    code = np.zeros(len(xy), dtype=np.uint64)
    for b in range(16):
        code |= ((q[:, 0] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b)
        code |= ((q[:, 1] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b + 1)
    return np.argsort(code, kind="stable")


def checked_start(positions, box, cell_types, types, seed, angles, mu):
    """Validate a tissue's starting fields: ``(Lx, Ly, types, table, xy wrapped into the box, ct, angles, mu)``."""
    Lx, Ly = box_pair(box)
    types = tuple(types)
    table = pack_types(types)
    try:
        xy = real_array("positions", positions)
    except (ValueError, TypeError) as e:  # ragged lists: numpy refuses them
        raise ValueError(f"positions: {e}") from None
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2); got {xy.shape}")
    n = len(xy)
    if n < MIN_CELLS:
        raise ValueError(f"n = {n} cells is too few; allowed: n >= {MIN_CELLS} (periodic triangulation)")
    if not np.all(np.isfinite(xy)):
        bad = int(np.nonzero(~np.isfinite(xy).all(1))[0][0])
        raise ValueError(f"positions[{bad}] = {xy[bad].tolist()} is not finite; allowed: finite coordinates")
    ct = np.asarray(cell_types)
    if ct.dtype.kind not in "iuf":
        raise ValueError(f"cell_types must be integer indices into types; got dtype {ct.dtype}")
    if ct.shape != (n,):
        raise ValueError(f"cell_types must have shape ({n},); got {ct.shape}")
    if not np.issubdtype(ct.dtype, np.integer):
        if not np.all(np.isfinite(ct)) or np.any(ct != np.round(ct)):
            raise ValueError("cell_types must be integer indices into types")
    ct = ct.astype(np.int64)
    if ct.min() < 0 or ct.max() >= len(types):
        raise ValueError(f"cell_types hold {int(ct.min())}..{int(ct.max())}; allowed: 0..{len(types) - 1}")
    if angles is None:
        ang = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0]).uniform(0, 2 * np.pi, n)
    else:
        ang = real_array("angles", angles)
        if ang.shape != (n,) or not np.all(np.isfinite(ang)):
            raise ValueError(f"angles must be {n} finite numbers")
    mu = float(mu)
    if not (math.isfinite(mu) and mu > 0):
        raise invalid("mu", mu, "(0, inf), finite")
    xy = xy.copy()
    xy[:, 0] = np.mod(xy[:, 0], Lx)
    xy[:, 1] = np.mod(xy[:, 1], Ly)
    xy[xy[:, 0] >= Lx, 0] = 0.0
    xy[xy[:, 1] >= Ly, 1] = 0.0
    spacing = math.sqrt(Lx * Ly / n)
    tree = cKDTree(xy, boxsize=[Lx, Ly])
    dmin, _ = tree.query(xy, k=2)
    i = int(np.argmin(dmin[:, 1]))
    if dmin[i, 1] < MIN_SEPARATION * spacing:
        raise ValueError(
            f"positions[{i}] is {dmin[i, 1]:.3g} from its nearest neighbour; allowed: separation >= "
            f"{MIN_SEPARATION:g} x mean spacing = {MIN_SEPARATION * spacing:.3g}")
    return Lx, Ly, types, table, xy, ct, ang, mu


def random_start(n, types, fractions, seed, box, min_separation, lloyd):
    """Positions (hard-core uniform, Z-ordered), box and exact-proportion types of ``Tissue.random``:
    ``(xy, (Lx, Ly), ct, types)``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValueError(f"n = {n!r} must be an integer >= {MIN_CELLS}")
    n = int(n)
    if n < MIN_CELLS:
        raise ValueError(f"n = {n} cells is too few; allowed: n >= {MIN_CELLS} (periodic triangulation)")
    types = [CellType()] if types is None else list(types)
    if fractions is None:
        fractions = [1.0] + [0.0] * (len(types) - 1)
    fr = np.asarray(fractions, dtype=np.float64)
    if fr.shape != (len(types),):
        raise ValueError(f"fractions has {fr.size} entries for {len(types)} types")
    if not np.all(np.isfinite(fr)) or np.any(fr < 0) or abs(fr.sum() - 1.0) > 1e-9:
        raise ValueError(f"fractions = {fr.tolist()} are invalid; allowed: non-negative, summing to 1")
    Lx, Ly = box_pair(math.sqrt(n) if box is None else box)
    ms = float(min_separation)
    if not (math.isfinite(ms) and 0 <= ms <= 0.6):
        raise invalid("min_separation", min_separation, "[0, 0.6] mean spacings")
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 1, (n, 2)) * [Lx, Ly]
    r = ms * math.sqrt(Lx * Ly / n)
    for _ in range(1000):
        if r == 0:
            break
        pairs = cKDTree(xy, boxsize=[Lx, Ly]).query_pairs(r, output_type="ndarray")
        if len(pairs) == 0:
            break
        redo = np.unique(pairs[:, 1])
        xy[redo] = rng.uniform(0, 1, (len(redo), 2)) * [Lx, Ly]
        xy[xy[:, 0] >= Lx, 0] = 0.0
        xy[xy[:, 1] >= Ly, 1] = 0.0
    xy = xy[morton_order(xy, Lx, Ly)]
    counts = np.floor(fr * n).astype(int)
    rest = n - counts.sum()
    order = np.argsort(-(fr * n - counts), kind="stable")
    counts[order[:rest]] += 1
    ct = rng.permutation(np.repeat(np.arange(len(types)), counts))
    if isinstance(lloyd, bool) or not isinstance(lloyd, (int, np.integer)) or lloyd < 0:
        raise invalid("lloyd", lloyd, "an integer >= 0")
    return xy, (Lx, Ly), ct, types


def hexagonal_start(nx, ny, area):
    """Positions and box of a hexagonal lattice of ``nx * ny`` cells of area ``area`` (``ny`` even)."""
    for name, v in (("nx", nx), ("ny", ny)):
        if not isinstance(v, (int, np.integer)) or v < 3:
            raise invalid(f"{name}", v, "an integer >= 3")
    if ny % 2:
        raise invalid('ny', ny, 'an even integer (rows alternate)')
    area = float(area)
    if not (math.isfinite(area) and area > 0):
        raise invalid("area", area, "(0, inf)")
    d = math.sqrt(2.0 * area / math.sqrt(3.0))
    h = d * math.sqrt(3.0) / 2.0
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    x = (ii + 0.5 * (jj % 2) + 0.25) * d
    y = (jj + 0.5) * h
    xy = np.stack([x.ravel(), y.ravel()], 1)
    return xy, (nx * d, ny * h)


def lloyd_step(t):
    """Move every cell of ``t`` to the centroid of its Voronoi cell (construction only)."""
    t._geometry()
    n = t._n
    c = np.empty((n, 2))
    mech.centroids(t._tri, t._adj, 2 * n, n, t._dvec, t._area, c)
    t._pos[:n] += c
    t._rebuild("lloyd")


def reseed(t, seed, angles):
    """Tissue.reseed: the noise stream of ``seed``, new polarity angles if given, step counter 0."""
    if angles is not None:
        ang = real_array("angles", angles)
        if ang.shape != (t._n,) or not np.all(np.isfinite(ang)):
            raise ValueError(f"angles must be {t._n} finite numbers; got shape {ang.shape}")
        t._pol[: t._n, 0] = np.cos(ang)
        t._pol[: t._n, 1] = np.sin(ang)
    t._key = key_from_seed(seed)
    t._step = 0
