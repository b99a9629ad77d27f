"""Flip cycling: Delaunay flips per step against the real neighbour changes (issue 24, point 1).

    python -m studies.numerics.flip_cycling [--n 150] [--seeds 0 1 2] [--warmup 50] [--steps 20]
                                           [--before results/flip_cycling_before.json]

For every (p0, v0) of the grid and every seed: ``Tissue.random(n, types=[CellType(p0=p0, v0=v0)], seed)``,
``--warmup`` calls of ``step(1, 0.01, substep=True)``, then ``--steps`` more such calls, each measured:

- **flips per step**: the increase of ``stats["flips"]`` over the call (every flip of every Delaunay repair
  the call did: its substeps, refined and adaptive retries, and the retries it threw away);
- **real changes per step**: the edges that differ between periodic Delaunay triangulations built from
  scratch (scipy's Qhull on the periodic images, ``triangulation.build``) at the positions before and after
  the call, counted once per flip (half the symmetric difference).  A lower bound on the flips any repair
  needs: an edge that flips and flips back within the call is not counted.

A Lawson repair with consistent predicates, run once per step, flips close to the real changes (ratio about
1); a ratio far above is cycling.  A call of ``substep=True`` may take k substeps (the guard's choice), each
with its own repair (its forces need the Delaunay triangulation at its start), and an edge held at its flip
point flips at every substep and back, which the step-to-step count misses: the "ratio per substep",
flips / (k x real changes), is the repair's own ratio.  The report gives per (p0, v0) the range over seeds of
the per-seed mean flips and real changes per step, both ratios, the substeps per step, the wall time of the
step calls alone and what else the step loop did (refined and adaptive steps, rebuilds).  With ``--before
FILE`` (the json of a run on older code) the report puts those numbers beside this run's.
"""
from __future__ import annotations

import json
import os
import time
import warnings
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.sim import CellType, SimulationError, Tissue
from tissue_env.sim import triangulation as tg

SCRIPT = "-m studies.numerics.flip_cycling"
DT = 0.01
P0S = (4.4, 4.6, 5.0, 5.2, 5.5)
V0S = (0.05, 0.3, 1.0)


def fresh_edges(t):
    """Edges of a periodic Delaunay triangulation of ``t``'s positions built from scratch, as cell pairs
    (with the image offset only if a pair is joined twice, possible in tiny boxes)."""
    tri, off, _adj, _cc, _ = tg.build(t.positions, *t.box)
    e = tg.edge_set(tri, off, len(tri))
    pairs = {(i, j) for i, j, _dx, _dy in e}
    return pairs if len(pairs) == len(e) else e


def run_case(p0, v0, seed, n, warmup, steps):
    """Per-call flips and real changes of one tissue; returns a dict of lists and counters."""
    t = Tissue.random(n, types=[CellType(p0=p0, v0=v0)], seed=seed)
    out = {"p0": p0, "v0": v0, "seed": seed, "flips": [], "real": [], "substeps": [], "error": None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            for _ in range(warmup):
                t.step(1, DT, substep=True)
            s0 = t.stats
            e0 = fresh_edges(t)
            wall = 0.0
            for _ in range(steps):
                f0, k0 = t.stats_view()["flips"], t.stats_view()["steps"]
                w0 = time.perf_counter()
                t.step(1, DT, substep=True)
                wall += time.perf_counter() - w0
                out["flips"].append(int(t.stats_view()["flips"] - f0))
                out["substeps"].append(int(t.stats_view()["steps"] - k0))
                e1 = fresh_edges(t)
                out["real"].append(len(e0 ^ e1) // 2)
                e0 = e1
            out["seconds_per_step"] = wall / steps
        except SimulationError as exc:
            out["error"] = f"{exc.kind}: {str(exc)[:120]}"
            return out
    s1 = t.stats
    for key in ("steps", "refined_steps", "adaptive_steps", "adaptive_substeps", "rebuilds"):
        out[key] = int(s1.get(key, 0) - s0.get(key, 0))
    return out


def summarise(runs):
    """Per (p0, v0): ranges over seeds of the per-seed means."""
    rows = {}
    for r in runs:
        rows.setdefault((r["p0"], r["v0"]), []).append(r)
    out = []
    for (p0, v0), rs in sorted(rows.items()):
        ok = [r for r in rs if r["error"] is None and r["flips"]]
        errors = [r["error"] for r in rs if r["error"] is not None]
        d = {"p0": p0, "v0": v0, "seeds": len(rs), "errors": errors}
        if ok:
            fl = [float(np.mean(r["flips"])) for r in ok]
            re = [float(np.mean(r["real"])) for r in ok]
            ra = [f / max(x, 1e-9) for f, x in zip(fl, re)]
            # per repair: flips / (substeps x real changes), each substep needing its own repair
            rk = [sum(r["flips"]) / max(sum(k * x for k, x in zip(r["substeps"], r["real"])), 1e-9) for r in ok]
            ks = [float(np.mean(r["substeps"])) for r in ok]
            d.update(flips=(min(fl), max(fl)), real=(min(re), max(re)), ratio=(min(ra), max(ra)),
                     ratio_per_substep=(min(rk), max(rk)), substeps=(min(ks), max(ks)),
                     max_flips_one_step=max(max(r["flips"]) for r in ok),
                     seconds_per_step=max(r["seconds_per_step"] for r in ok),
                     refined=sum(r["refined_steps"] for r in ok), adaptive=sum(r["adaptive_steps"] for r in ok),
                     rebuilds=sum(r["rebuilds"] for r in ok))
        out.append(d)
    return out


def _rng(lo_hi, fmt="{:,.0f}"):
    lo, hi = lo_hi
    a, b = fmt.format(lo), fmt.format(hi)
    return a if a == b else f"{a}–{b}"


def table_lines(summary, before=None):
    prev = {(d["p0"], d["v0"]): d for d in (before or [])}
    cols = ["p0", "v0"]
    if before is not None:
        cols += ["flips/step before", "ratio before"]
    cols += ["flips/step", "real changes/step", "ratio", "substeps/step", "ratio per substep",
             "max flips in one step", "refined / adaptive / rebuilds", "ms/step"]
    rows = []
    for d in summary:
        row = [f"{d['p0']:g}", f"{d['v0']:g}"]
        if before is not None:
            b = prev.get((d["p0"], d["v0"]))
            if b is None or "flips" not in b:
                row += ["—", "—"]
            else:
                row += [_rng(b["flips"]), _rng(b["ratio"], "{:.1f}×")]
        if "flips" in d:
            row += [_rng(d["flips"]), _rng(d["real"]), _rng(d["ratio"], "{:.2f}×"), _rng(d["substeps"], "{:.1f}"),
                    _rng(d["ratio_per_substep"], "{:.2f}×"), f"{d['max_flips_one_step']:,}",
                    f"{d['refined']} / {d['adaptive']} / {d['rebuilds']}", f"{1e3 * d['seconds_per_step']:.2f}"]
        else:
            row += ["error"] * 8
        if d["errors"]:
            row[-1] += f" ({len(d['errors'])} errors: {d['errors'][0][:60]})"
        rows.append(row)
    return report.table(cols, rows)


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--n", type=int, default=150, help="cells (default 150)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default 0 1 2)")
    ap.add_argument("--warmup", type=int, default=50, help="step(1) calls before measuring (default 50)")
    ap.add_argument("--steps", type=int, default=20, help="measured step(1) calls (default 20)")
    ap.add_argument("--p0", type=float, nargs="+", default=list(P0S), help="p0 values")
    ap.add_argument("--v0", type=float, nargs="+", default=list(V0S), help="v0 values")
    ap.add_argument("--before", default=None, help="json of an earlier run to show beside this one")
    ap.add_argument("--name", default="flip_cycling", help="file stem of the report (default flip_cycling)")
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    runs = []
    w0 = time.perf_counter()
    grid = [(p0, v0, s) for p0 in args.p0 for v0 in args.v0 for s in args.seeds]
    for p0, v0, s in report.progress(grid, "cases", unit="case"):
        r = run_case(p0, v0, s, args.n, args.warmup, args.steps)
        runs.append(r)
        if r["error"] is None:
            report.say(f"p0 {p0:g} v0 {v0:g} seed {s}: flips/step {np.mean(r['flips']):9.1f}  real "
                       f"{np.mean(r['real']):6.1f}  {1e3 * r['seconds_per_step']:8.2f} ms/step")
        else:
            report.say(f"p0 {p0:g} v0 {v0:g} seed {s}: {r['error']}")
    summary = summarise(runs)
    before = None
    if args.before:
        before = json.loads(Path(args.before).read_text())["summary"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = report.header(
        "Flip cycling: Delaunay flips per step against real neighbour changes", args.command,
        f"{args.n} cells, one type (p0, v0), K = gamma = 1; {args.warmup} warm-up then {args.steps} measured calls "
        f"of `step(1, {DT}, substep=True)` per seed, seeds {' '.join(map(str, args.seeds))}.",
        "Flips: the increase of `stats['flips']` per call; real changes: edges that differ between Delaunay "
        "triangulations built from scratch before and after the call (a lower bound).  Ranges are over seeds "
        "of the per-seed means; the ratio is flips / real changes; refined / adaptive / rebuilds: summed over "
        "seeds and measured calls.",
        "ms/step: wall time of the step calls alone (the from-scratch builds excluded).",
        f"Load average at the end: {load:.2f} (2 cores, shared with other jobs: the ms/step are indicative).",
        f"Wall time of the study: {time.perf_counter() - w0:.0f} s.")
    if before is not None:
        lines += [f"'before': {args.before} (the same study on the code before the fix).", ""]
    lines += table_lines(summary, before)
    out = Path(args.out)
    report.write(out / f"{args.name}.md", lines)
    out.joinpath(f"{args.name}.json").write_text(json.dumps({"command": args.command, "summary": summary,
                                                            "runs": runs}, indent=1) + "\n")
    return summary


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
