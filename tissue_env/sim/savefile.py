"""Validation of a :meth:`Tissue.save` file before any kernel sees it (pure numpy).

A save file is untrusted input: a triangle index out of range reaches the
compiled kernels as an out-of-bounds memory access (a segfault, or silent
garbage), a cell type above the type table reads someone else's parameters.
:func:`check_state` checks every field, in order, and raises ``ValueError``
naming the first bad one, its value and what is allowed.

The triangulation must be a valid periodic triangulation of the torus, not
only in range: ``2 n`` triangles; adjacency an involution whose twin edges
join the same two cells with the same periodic image vector; ``cc[v]`` a
corner of ``v``; the corners of every cell one closed ring (a closed,
orientable surface with V - E + F = 0: a torus); every triangle positively
oriented, and their areas summing to the box area (a covering of degree 1,
so the triangles tile the box once); and Delaunay (no far vertex inside a
circumcircle by more than ``DELAUNAY_RTOL`` r^2), as every saved state is: a
file whose box or positions were changed under its triangulation (a doubled
box still tiles, with stretched triangles) is refused.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from tissue_env._checks import invalid

from . import state
from .growth import Growth
from .params import FIELDS, CellType, pack_types
from .state import STATE

VERSIONS = (1,)
ARRAYS = tuple(STATE)   # the state arrays (state.py), each checked below
META_KEYS = ("box", "mu", "key", "step", "types", "stats", "version", "growth")
STAT_INTS = ("flips", "rebuilds", "steps", "refined_steps", "births", "deaths", "adaptive_steps", "adaptive_substeps",
             "tracked_steps")
POS_BOUND = 16      # unwrapped positions within [-16 L, 17 L] (a wrap every 256 steps keeps them near [0, L))
OFF_BOUND = 8       # |image offset| of a triangle corner (wrap keeps corner 0 at 0, the others at +-1 or so)
AREA_RTOL = 1e-9    # triangle areas must sum to Lx * Ly within this relative error
DELAUNAY_RTOL = 1e-6  # a far vertex may sit inside a circumcircle by this fraction of r^2 (round-off, ties)


def _fail(field, value, allowed, width=None):
    raise invalid(f"save file: {field}", value, allowed, width=width)


def _wrong(field, what, allowed):
    raise ValueError(f"save file: {field} holds {what}, which is invalid; allowed: {allowed}")


def _missing(field, allowed):
    raise ValueError(f"save file: {field} is missing; allowed: {allowed}")


def _num(field, v, lo, hi, integer=False, lo_open=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(field, v, f"a number in {'(' if lo_open else '['}{lo}, {hi}]")
    if integer and not isinstance(v, int):
        _fail(field, v, f"an integer in [{lo}, {hi}]")
    if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
        close = "]" if math.isfinite(hi) else ")"
        _fail(field, v, f"{'(' if lo_open else '['}{lo}, {hi}{close}{', an integer' if integer else ', finite'}")
    return v


def _array(arrays, name, shape, kind):
    a = arrays[name]
    if a.dtype.kind not in kind:
        _fail(f"{name}.dtype", a.dtype, {"f": "a float dtype", "iu": "an integer dtype"}[kind])
    if a.shape != shape:
        _fail(f"{name}.shape", a.shape, f"{shape}")
    return a


def _int_range(name, a, lo, hi):
    if a.size and (int(a.min()) < lo or int(a.max()) > hi):
        bad = np.nonzero((a < lo) | (a > hi))
        idx = tuple(int(b[0]) for b in bad)
        _fail(f"{name}[{', '.join(map(str, idx))}]", int(a[idx]), f"{lo}..{hi}")


def check_meta(meta):
    """The JSON part: returns the parsed types and growth."""
    if not isinstance(meta, dict):
        _fail("meta", meta, f"a JSON object (got a {type(meta).__name__})", width=80)
    for k in META_KEYS:
        if k not in meta:
            _missing(f"meta['{k}']", f"present (keys {list(META_KEYS)})")
    if meta["version"] not in VERSIONS or isinstance(meta["version"], bool):
        _fail("version", meta["version"], f"one of {list(VERSIONS)}")
    box = meta["box"]
    if not isinstance(box, list) or len(box) != 2:
        _fail("box", box, "a list [Lx, Ly]")
    for i, b in enumerate(box):
        _num(f"box[{i}]", b, 0, 1e12, lo_open=True)
    _num("mu", meta["mu"], 0, math.inf, lo_open=True)
    key = meta["key"]
    if not isinstance(key, str) or not key.isdigit() or not 0 <= int(key) < 2 ** 64:
        _fail("key", key, "a decimal string of an integer in [0, 2**64)")
    _num("step", meta["step"], 0, 2 ** 62, integer=True)
    types = meta["types"]
    if not isinstance(types, list) or not types:
        _fail("types", types, "a non-empty list of cell types", width=80)
    parsed = []
    for i, t in enumerate(types):
        if not isinstance(t, dict) or set(t) != set(FIELDS):
            _fail(f"types[{i}]", t, f"an object with exactly the fields {list(FIELDS)}", width=120)
        for f in FIELDS:
            if isinstance(t[f], bool) or not isinstance(t[f], (int, float)):
                _fail(f"types[{i}].{f}", t[f], "a number")
        try:
            parsed.append(CellType(**t))
        except ValueError as e:
            raise ValueError(f"save file: types[{i}]: {e}") from None
    st = meta["stats"]
    if not isinstance(st, dict):
        _fail("stats", st, "an object", width=80)
    for k in STAT_INTS:
        if k in st:
            _num(f"stats['{k}']", st[k], 0, 2 ** 62, integer=True)
    rr = st.get("rebuild_reasons", [])
    if not isinstance(rr, list) or not all(isinstance(r, list) and len(r) == 2 and isinstance(r[0], int)
                                           and not isinstance(r[0], bool) and isinstance(r[1], str) for r in rr):
        _fail("stats['rebuild_reasons']", rr, "a list of [step, reason] pairs", width=80)
    g = meta["growth"]
    growth = None
    if g is not None:
        if not isinstance(g, dict):
            _fail("growth", g, "null or an object of Growth fields", width=80)
        try:
            growth = Growth(**g)
        except TypeError as e:
            _fail("growth", g, f"the fields of Growth ({e})", width=120)
        except ValueError as e:
            raise ValueError(f"save file: growth: {e}") from None
    return parsed, growth


def check_state(meta, arrays, min_cells):
    """Validate a whole save (meta dict, dict of arrays); return the arrays cast to the kernels' dtypes.

    Raises ValueError naming the first bad field."""
    types, growth = check_meta(meta)
    for k in ARRAYS:
        if k not in arrays:
            _missing(f"array '{k}'", f"present (arrays {list(ARRAYS)})")
    pos = arrays["pos"]
    if pos.ndim != 2 or pos.shape[1:] != (2,):
        _fail("pos.shape", pos.shape, "(n, 2)")
    n = pos.shape[0]
    if n < min_cells:
        _fail("n (rows of pos)", n, f">= {min_cells}")
    Lx, Ly = float(meta["box"][0]), float(meta["box"][1])
    pos = _array(arrays, "pos", (n, 2), "f").astype(np.float64)
    if not np.all(np.isfinite(pos)):
        _wrong("pos", "non-finite values", "finite coordinates")
    for d, L in ((0, Lx), (1, Ly)):
        c = pos[:, d]
        if c.min() < -POS_BOUND * L or c.max() > (POS_BOUND + 1) * L:
            _wrong(f"pos[:, {d}]", f"range [{c.min():.6g}, {c.max():.6g}]",
                  f"[-{POS_BOUND} L, {POS_BOUND + 1} L] with L = {L:g} (unwrapped positions stay near the box)")
    pol = _array(arrays, "pol", (n, 2), "f").astype(np.float64)
    if not np.all(np.isfinite(pol)):
        _wrong("pol", "non-finite values", "finite unit vectors")
    nrm = np.hypot(pol[:, 0], pol[:, 1])
    if np.any(np.abs(nrm - 1.0) > 1e-6):
        i = int(np.argmax(np.abs(nrm - 1.0)))
        _fail(f"pol[{i}]", pol[i].tolist(), "a unit vector (|n| = 1 within 1e-6)")
    ctype = _array(arrays, "ctype", (n,), "iu")
    _int_range("ctype", ctype, 0, len(types) - 1)
    m = 2 * n
    tri = _array(arrays, "tri", (m, 3), "iu")
    _int_range("tri", tri, 0, n - 1)
    off = _array(arrays, "off", (m, 3, 2), "iu")
    _int_range("off", off, -OFF_BOUND, OFF_BOUND)
    adj = _array(arrays, "adj", (m, 3), "iu")
    _int_range("adj", adj, 0, 3 * m - 1)
    cc = _array(arrays, "cc", (n,), "iu")
    _int_range("cc", cc, 0, 3 * m - 1)
    tri = tri.astype(np.int64)
    off = off.astype(np.int64)
    adj = adj.astype(np.int64)
    cc = cc.astype(np.int64)
    _check_triangulation(pos, tri, off, adj, cc, n, Lx, Ly)
    out = {"pos": pos, "pol": pol, "ctype": ctype.astype(np.int32), "tri": tri.astype(np.int32),
           "off": off.astype(np.int8), "adj": adj.astype(np.int32), "cc": cc.astype(np.int32)}
    return out, types, growth


def _check_triangulation(pos, tri, off, adj, cc, n, Lx, Ly):
    """The triangulation is a valid periodic Delaunay triangulation of the torus (module docstring), checked
    in order: :func:`_check_adjacency`, :func:`_check_rings`, :func:`_check_tiling`, :func:`_check_delaunay`.

    :param pos: the positions, (n, 2).
    :param tri: the triangles' corner cells, (2 n, 3), in range.
    :param off: the corners' image offsets, (2 n, 3, 2).
    :param adj: the neighbour corners, (2 n, 3), in range.
    :param cc: a corner of every cell, (n,), in range.
    :param n: the cells.
    :param Lx: the box's width.
    :param Ly: its height.
    :raises ValueError: naming the first bad field."""
    t = np.arange(2 * n)[:, None]
    j = np.arange(3)[None, :]
    at, am = _check_adjacency(tri, off, adj, t, j)
    _check_rings(tri, adj, cc, n)
    P, box = _check_tiling(pos, tri, off, n, Lx, Ly)
    _check_delaunay(pos, tri, off, at, am, t, j, P, box)


def _check_adjacency(tri, off, adj, t, j):
    """Three distinct cells per triangle; the adjacency an involution with no fixed triangle; twin edges join
    the same two cells (reversed) with the same image vector.

    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param adj: the neighbour corners.
    :param t: the triangle indices, a column.
    :param j: the corner indices, a row.
    :returns: ``(at, am)``: the neighbour triangle and its corner, for each corner.
    :raises ValueError: naming the first bad entry."""
    if np.any(tri == np.roll(tri, 1, axis=1)):
        r = int(np.nonzero((tri == np.roll(tri, 1, axis=1)).any(1))[0][0])
        _fail(f"tri[{r}]", tri[r].tolist(), "three distinct cells")
    at, am = adj // 3, adj % 3
    back = adj[at, am]
    bad = (back != 3 * t + j) | (at == t)
    if bad.any():
        r, k = (int(x[0]) for x in np.nonzero(bad))
        _fail(f"adj[{r}, {k}]", int(adj[r, k]), "a corner id of another triangle whose adj entry points back "
              "(a symmetric adjacency)")
    j1, j2 = (j + 1) % 3, (j + 2) % 3
    m1, m2 = (am + 1) % 3, (am + 2) % 3
    same = (tri[at, m1] == tri[t, j2]) & (tri[at, m2] == tri[t, j1])
    vec = off[t, j2] - off[t, j1]
    vec_n = off[at, m1] - off[at, m2]
    same &= (vec == vec_n).all(-1)
    if not same.all():
        r, k = (int(x[0]) for x in np.nonzero(~same))
        _fail(f"adj[{r}, {k}] / off", int(adj[r, k]), "twin edges with the same two cells and image vector")
    return at, am


def _check_rings(tri, adj, cc, n):
    """``cc[v]`` is a corner of ``v``, and every cell's corners form one closed ring (the walk
    next = adj[t, k+1] -> corner (m'+1) of t'): a closed, orientable surface.

    :param tri: the triangles' corner cells.
    :param adj: the neighbour corners.
    :param cc: a corner of every cell.
    :param n: the cells.
    :raises ValueError: naming the first bad cell."""
    flat = tri.ravel()
    if np.any(flat[cc] != np.arange(n)):
        v = int(np.nonzero(flat[cc] != np.arange(n))[0][0])
        _fail(f"cc[{v}]", int(cc[v]), f"a corner id 3 t + k with tri[t, k] == {v}")
    deg = np.bincount(flat, minlength=n)
    c = np.arange(6 * n)
    ct, ck = c // 3, c % 3
    a = adj[ct, (ck + 1) % 3]
    nxt = 3 * (a // 3) + (a % 3 + 1) % 3
    cur = cc.copy()
    ring_len = np.zeros(n, dtype=np.int64)
    alive = np.ones(n, dtype=bool)
    for s in range(1, int(deg.max()) + 1):
        cur = np.where(alive, nxt[cur], cur)
        back = alive & (cur == cc)
        ring_len[back] = s
        alive &= ~back
        if not alive.any():
            break
    if np.any(ring_len != deg):
        v = int(np.nonzero(ring_len != deg)[0][0])
        _wrong(f"ring of cell {v}", f"{ring_len[v]} of its {deg[v]} corners",
              "one closed ring through all corners of the cell (a torus triangulation)")


def _check_tiling(pos, tri, off, n, Lx, Ly):
    """Positively oriented triangles tiling the box exactly once (their areas summing to the box's).

    :param pos: the positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param n: the cells.
    :param Lx: the box's width.
    :param Ly: its height.
    :returns: ``(P, box)``: the triangles' corner points, (2 n, 3, 2), and the box sides.
    :raises ValueError: naming the first bad triangle, or the total area."""
    box = np.array([Lx, Ly])
    P = pos[tri] + off * box
    cr = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
          - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    if not np.all(cr > 0):
        r = int(np.nonzero(~(cr > 0))[0][0])
        _wrong(f"triangle {r}", f"cells {tri[r].tolist()} with signed area {cr[r] / 2:.3g}",
              "counter-clockwise triangles of positive area (positions, offsets and box consistent)")
    total = 0.5 * float(np.sum(cr))
    if abs(total - Lx * Ly) > AREA_RTOL * Lx * Ly * max(1.0, math.sqrt(n)):
        _wrong("triangulation", f"triangles of total area {total:.12g}",
              f"total area = box area {Lx * Ly:.12g} (the triangles tile the box once)")
    return P, box


def _check_delaunay(pos, tri, off, at, am, t, j, P, box):
    """Delaunay: the far vertex of every edge's twin lies outside the circumcircle (in this triangle's
    frame), within ``DELAUNAY_RTOL`` r^2.

    :param pos: the positions.
    :param tri: the triangles' corner cells.
    :param off: the corners' image offsets.
    :param at: each corner's neighbour triangle.
    :param am: its corner there.
    :param t: the triangle indices, a column.
    :param j: the corner indices, a row.
    :param P: the triangles' corner points.
    :param box: the box sides.
    :raises ValueError: naming the first triangle with a cell inside its circumcircle."""
    j1, m2 = (j + 1) % 3, (am + 2) % 3
    b = P[:, 1] - P[:, 0]
    c2 = P[:, 2] - P[:, 0]
    d = 2.0 * (b[:, 0] * c2[:, 1] - b[:, 1] * c2[:, 0])
    bb = (b * b).sum(1)
    cc2 = (c2 * c2).sum(1)
    h = np.stack([(c2[:, 1] * bb - b[:, 1] * cc2) / d, (b[:, 0] * cc2 - c2[:, 0] * bb) / d], 1)
    r2 = (h * h).sum(1)
    s = tri[at, am]
    sxy = pos[s] + (off[at, am] + off[t, j1] - off[at, m2]) * box - P[:, 0][:, None, :]
    dist2 = ((sxy - h[:, None, :]) ** 2).sum(-1)
    inside = dist2 < r2[:, None] * (1.0 - DELAUNAY_RTOL)
    if inside.any() or not np.all(np.isfinite(dist2)):
        r, k = (int(x[0]) for x in np.nonzero(inside | ~np.isfinite(dist2)))
        _wrong(f"triangle {r}", f"cells {tri[r].tolist()} with cell {int(s[r, k])} inside its circumcircle",
              "a Delaunay triangulation of the saved positions in the saved box (as every save is)")


def to_state(t):
    """(meta, arrays): what Tissue.save writes and Tissue.copy passes on."""
    n = t._n
    meta = {"box": [t._Lx, t._Ly], "mu": t._mu, "key": str(t._key), "step": t._step,
            "types": [{f: getattr(ty, f) for f in FIELDS} for ty in t._types],
            "stats": t._stats, "version": 1,
            "growth": None if t.growth is None else dataclasses.asdict(t.growth)}
    return meta, state.arrays(t, n)


def from_state(cls, saved):
    """A ``cls`` (Tissue) from :func:`to_state`'s (meta, arrays), already checked (the one path that skips
    ``__init__``)."""
    meta, a = saved
    types = [CellType(**ty) for ty in meta["types"]]
    t = cls.__new__(cls)
    t._Lx, t._Ly = meta["box"]
    t._types = tuple(types)
    t._set_table(pack_types(types))
    t._mu = float(meta["mu"])
    t._key = int(meta["key"])
    t._step = int(meta["step"])
    n = len(a["pos"])
    t._n = n
    t._alloc(n)
    state.put(t, a)
    st = dict(meta["stats"])
    st["rebuild_reasons"] = [tuple(r) for r in st["rebuild_reasons"]]
    t._stats = st
    t._runtime()
    if meta.get("growth") is not None:
        t._growth = Growth(**meta["growth"])
    return t


def write(t, path):
    """Tissue.save: to a temporary name beside ``path``, then renamed over it (``os.replace``): a process
    killed while it saves leaves the old file (or none), never a part of the new one."""
    from .._files import atomic_path

    meta, arrays = to_state(t)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def read(cls, path, min_cells):
    """Tissue.load: parse the archive, check every field (:func:`check_state`), then build."""
    with open(path, "rb") as fh:  # a missing file stays FileNotFoundError
        try:
            z = np.load(fh, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("a single array, not an .npz archive")
            with z:
                if "meta" not in z.files:
                    raise ValueError("no 'meta' entry")
                raw = z["meta"]
                if raw.dtype.kind != "U" or raw.shape != ():
                    raise ValueError(f"'meta' is {raw.dtype} of shape {raw.shape}, not one JSON string")
                meta = json.loads(str(raw))
                arrays = {k: z[k] for k in ARRAYS if k in z.files}
        except Exception as e:  # noqa: BLE001  any failure to parse a foreign archive: zipfile, zlib, numpy, json
            raise ValueError(f"{os.fspath(path)!s} is not a readable tissue save file: {e}") from None
    try:
        arrays, types, growth = check_state(meta, arrays, min_cells)
        if growth is not None:
            growth.mutation_table(len(types))   # its mutation rules name types of this tissue
    except ValueError as e:
        raise ValueError(f"{os.fspath(path)!s}: {e}") from None
    meta = dict(meta, types=[ty.as_dict() for ty in types])
    meta["stats"] = dict({k: 0 for k in ("flips", "rebuilds", "steps", "refined_steps", "births", "deaths")},
                         **meta["stats"])
    meta["stats"].setdefault("rebuild_reasons", [])
    t = cls._from_state((meta, arrays))
    t._growth = growth
    return t
