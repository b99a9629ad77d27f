"""Crafted save files: random corruptions of valid saves (indices, dtypes, shapes, values, meta, bytes).

``python tests/_savefile_corrupt.py N SEED OUTDIR`` loads N corrupted files and prints one JSON line of
counts.  Run in a subprocess by tests/test_savefile.py, so that a crash shows as a signal exit; the
mutators are shared with tests/test_fuzz.py.

Every file must either be refused with ``ValueError`` or load into a state that passes the full
consistency check (:func:`consistent`): finite areas equal to a fresh rebuild's from the loaded
positions, summing to the box area, and one step that ends in a valid state or a SimulationError.
"""
from __future__ import annotations

import io
import json
import sys
import traceback
from pathlib import Path

import numpy as np

from tissue_env.sim import CellType, Growth, SimulationError, Tissue

INT_ARRAYS = ("ctype", "tri", "off", "adj", "cc")
FLOAT_ARRAYS = ("pos", "pol")
ALL = INT_ARRAYS + FLOAT_ARRAYS


def valid_saves():
    """A few valid saves (bytes) of different kinds: two types after steps, with growth, a lattice."""
    out = []
    t = Tissue.random(24, types=[CellType(), CellType(a0=0.9, p0=3.5)], fractions=[0.5, 0.5], seed=1)
    t.step(40)
    out.append(t)
    g = Tissue.random(20, types=[CellType(r0=0.2)], seed=2)
    g.growth = Growth(sampler="bernoulli")
    g.step(30)
    out.append(g)
    out.append(Tissue.hexagonal(4, 4))
    blobs = []
    for t in out:
        buf = io.BytesIO()
        meta, arrays = t._state()
        np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
        blobs.append(buf.getvalue())
    return blobs


def _edge_ints(rng, a, n):
    vals = [-1, -(2 ** 31), 2 ** 31 - 1, n, 2 * n, 6 * n, 6 * n - 1, 10 ** 6, 2 ** 30, 127, -128, 8, 9, -9, 3, 0, 1]
    if rng.random() < 0.5:
        return int(rng.choice(vals))
    return int(rng.integers(-3, max(4, 6 * n + 3)))


def mutate(blob, rng):
    """One random corruption of a save (bytes in, bytes out) and its description."""
    z = np.load(io.BytesIO(blob))
    d = {k: z[k] for k in z.files}
    meta = json.loads(str(d["meta"]))
    n = len(d["pos"])
    box0 = list(meta["box"])
    type0 = dict(meta["types"][0])
    types0 = list(meta["types"])
    kind = rng.choice(["int", "int", "int", "float", "float", "dtype", "shape", "drop", "perm", "meta", "meta",
                       "rawmeta", "bytes", "several"])
    what = str(kind)

    def one(kind):
        nonlocal what
        if kind == "int":
            k = str(rng.choice(INT_ARRAYS))
            a = d[k].astype(np.int64)
            idx = tuple(int(rng.integers(s)) for s in a.shape)
            a[idx] = _edge_ints(rng, a, n)
            d[k] = a.astype(d[k].dtype) if rng.random() < 0.3 and np.can_cast(a.min(), d[k].dtype) \
                and np.can_cast(a.max(), d[k].dtype) else a
            what = f"{k}{list(idx)}={a[idx]}"
        elif kind == "float":
            k = str(rng.choice(FLOAT_ARRAYS))
            a = d[k].copy()
            idx = tuple(int(rng.integers(s)) for s in a.shape)
            L = box0[idx[-1] if k == "pos" else 0]
            a[idx] = rng.choice([np.nan, np.inf, -np.inf, 1e300, -1e300, a[idx] + L, a[idx] - L, a[idx] + 1e-3,
                                 a[idx] + 0.3, 0.0, a[idx] * 2, 100 * L, -17 * L])
            d[k] = a
            what = f"{k}{list(idx)}={a[idx]}"
        elif kind == "dtype":
            k = str(rng.choice(ALL))
            dt = rng.choice(["float32", "float16", "int8", "int16", "int64", "uint8", "uint64", "bool", "complex128",
                             "U3", "float64", "int32"])
            with np.errstate(all="ignore"):
                d[k] = d[k].astype(dt)
            what = f"{k}.astype({dt})"
        elif kind == "shape":
            k = str(rng.choice(ALL))
            a = d[k]
            op = int(rng.integers(5))
            d[k] = [a[:-1], np.concatenate([a, a[:1]]), a.reshape(-1), a[..., None], a[:0]][op]
            what = f"{k} shape op {op}"
        elif kind == "drop":
            k = str(rng.choice(ALL + ("meta",)))
            del d[k]
            what = f"drop {k}"
        elif kind == "perm":
            k = str(rng.choice(["tri", "adj", "off", "cc", "ctype", "pos"]))
            a = d[k].copy()
            i, j = (int(x) for x in rng.integers(len(a), size=2))
            if rng.random() < 0.5 and a.ndim >= 2:
                a[i] = a[i][::-1].copy()
            else:
                a[[i, j]] = a[[j, i]]
            d[k] = a
            what = f"perm {k} {i} {j}"
        elif kind == "meta":
            key = str(rng.choice(["box", "mu", "key", "step", "types", "stats", "version", "growth"]))
            L = box0[0]
            choices = {
                "box": [[2 * L, 2 * L], [L, -L], [0, L], [L], "x", None, [L * (1 + 1e-6), L], [1e300, 1e300],
                        [L, L, L]],
                "mu": [-1.0, 0.0, float("nan"), float("inf"), "1", None, True, 1e-300, 2.0],
                "key": ["-1", "abc", 5, str(2 ** 64), "", None, "12"],
                "step": [-1, 1.5, "3", None, 2 ** 70, True, 10],
                "types": [[], None, [{"a0": 1}], [dict(type0, a0=-1.0)], [dict(type0, K="x")],
                          [dict(type0, foo=1.0)], types0[:1], types0 * 2, "t"],
                "stats": [None, [], {"flips": -1}, {"rebuild_reasons": "x"}, {"rebuild_reasons": [[1]]}, {}],
                "version": [99, 0, "1", None, True, 1.0],
                "growth": [{"law": "nope"}, {"foo": 1}, [], "x", {"max_cells": -5}, None],
            }[key]
            v = choices[int(rng.integers(len(choices)))]
            if rng.random() < 0.1:
                meta.pop(key, None)
                what = f"meta pop {key}"
            else:
                meta[key] = v
                what = f"meta {key}={v!r}"[:100]
        elif kind == "rawmeta":
            op = int(rng.integers(4))
            d["meta"] = [np.array("{not json"), np.array(3), np.array(["a", "b"]), np.array("[]")][op]
            what = f"raw meta op {op}"
        return None

    if kind == "several":
        for _ in range(int(rng.integers(2, 4))):
            one(str(rng.choice(["int", "float", "perm", "meta"])))
        what = "several"
    elif kind != "bytes":
        one(kind)
    if "meta" in d and d["meta"].dtype.kind == "U" and d["meta"].shape == () and kind not in ("rawmeta",) \
            and not (kind == "drop" and what == "drop meta"):
        d["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **d)
    data = buf.getvalue()
    if kind == "bytes":
        b = bytearray(blob)
        op = int(rng.integers(3))
        if op == 0:
            b = b[: int(rng.integers(len(b)))]
        else:
            for _ in range(int(rng.integers(1, 20))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
        data = bytes(b)
        what = f"bytes op {op}"
    return data, what


def consistent(t):
    """Full check of a loaded tissue; returns None if consistent, else what is wrong."""
    a = t.areas()
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        return "non-finite or non-positive areas"
    box = t.box
    if abs(a.sum() - box[0] * box[1]) > 1e-8 * box[0] * box[1]:
        return f"areas sum to {a.sum()} not {box[0] * box[1]}"
    try:
        fresh = Tissue.from_positions(t.positions, box, t.cell_types, t.types)
    except ValueError as e:
        return f"fresh rebuild refused the loaded positions: {e}"
    if not np.allclose(fresh.areas(), a, rtol=1e-9, atol=1e-12):
        return "areas differ from a fresh rebuild's"
    if len(t.neighbors()) != t.n:
        return "neighbour lists"
    try:
        t.step(1)
    except (SimulationError, ValueError):
        return None
    if not np.all(np.isfinite(t.positions)) or not np.all(np.isfinite(t.areas())):
        return "non-finite after one step"
    return None


def run(n_files, seed, outdir):
    blobs = valid_saves()
    rng = np.random.default_rng(seed)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    counts = {"files": 0, "refused": 0, "accepted_consistent": 0, "silent_garbage": 0, "other_exception": 0}
    bad = []
    path = out / "f.npz"
    for i in range(n_files):
        data, what = mutate(blobs[i % len(blobs)], rng)
        path.write_bytes(data)
        counts["files"] += 1
        try:
            t = Tissue.load(path)
        except ValueError as e:
            if not str(e):
                bad.append(f"{what}: empty message")
                counts["other_exception"] += 1
            counts["refused"] += 1
            continue
        except Exception as e:  # noqa: BLE001  (the point: nothing but ValueError)
            counts["other_exception"] += 1
            bad.append(f"{what}: {type(e).__name__}: {e} {traceback.format_exc()[-300:]}")
            continue
        try:
            why = consistent(t)
        except Exception as e:  # noqa: BLE001
            why = f"{type(e).__name__}: {e}"
        if why is None:
            counts["accepted_consistent"] += 1
        else:
            counts["silent_garbage"] += 1
            bad.append(f"{what}: {why}")
    counts["bad"] = bad[:20]
    return counts


if __name__ == "__main__":
    print(json.dumps(run(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3])))
