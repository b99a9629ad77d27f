"""The bounded cost of a control step (issue 33, point 3): the resistance patient and 18 spreads around it.

    python -m studies.numerics.stiffening [--seed 7] [--spreads 18] [--lo 0.25] [--hi 0.35] [--known 0.3465]

For the resistance task's patient ``--seed`` at its known stiffening spread (``--known``, the case that ended
"error" before) and at ``--spreads`` spreads evenly in [``--lo``, ``--hi``], one untreated episode
(``TherapyEnv(preset("resistance", variation=Variation(variants=..., spread=s)))``, zero dose every control
step; single process).  Per episode: its outcome (``info["reason"]``; "error" would be a failure of the
bound), the control steps it ran, the largest substeps per mechanics step of any control step (the tissue's
``time_steps`` over the control step / ``steps_per_control``) against ``TherapyConfig.max_substeps``, and the
slowest control step's wall time (``time.perf_counter`` around ``env.step``) and the episode's.  Writes
``results/stiffening.md``.
"""
from __future__ import annotations

import time

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.envs import TherapyEnv, Variation, preset
from tissue_env.envs.config import MAX_STIFFENING

SCRIPT = "-m studies.numerics.stiffening"


def episode(spread: float, seed: int) -> dict:
    """One untreated episode of the resistance patient ``seed`` at ``spread``.

    :param spread: the variation's spread.
    :param seed: the patient's reset seed.
    :returns: outcome, control steps, the largest substeps per mechanics step, the slowest control step's
        seconds, the episode's seconds, and the configuration's ``max_substeps``.
    """
    base = preset("resistance")
    env = TherapyEnv(preset("resistance", variation=Variation(variants=base.variation.variants, spread=spread)))
    cfg = env.unwrapped.config
    t0 = time.perf_counter()
    env.reset(seed=seed)
    a = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    k, slow, n = 0.0, 0.0, 0
    while True:
        s0 = env.unwrapped.core.tissue.time_steps
        t = time.perf_counter()
        _obs, _r, term, trunc, info = env.step(a)
        slow = max(slow, time.perf_counter() - t)
        k = max(k, (env.unwrapped.core.tissue.time_steps - s0) / cfg.steps_per_control)
        n += 1
        if term or trunc:
            break
    out = {"spread": spread, "reason": info["reason"], "error": info.get("error", ""), "control_steps": n,
           "max_k": k, "slowest_s": slow, "episode_s": time.perf_counter() - t0, "max_substeps": cfg.max_substeps}
    env.close()
    return out


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--seed", type=int, default=7, help="the patient's reset seed (default 7)")
    ap.add_argument("--known", type=float, default=0.3465, help="the known stiffening spread (default 0.3465)")
    ap.add_argument("--spreads", type=int, default=18, help="spreads in [lo, hi] (default 18)")
    ap.add_argument("--lo", type=float, default=0.25)
    ap.add_argument("--hi", type=float, default=0.35)
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    spreads = [args.known] + [float(s) for s in np.linspace(args.lo, args.hi, args.spreads)]
    runs = []
    for i, s in enumerate(report.progress(spreads, "episodes", unit="episode")):
        r = episode(s, args.seed)
        r["case"] = "known" if i == 0 else "grid"
        runs.append(r)
        report.say(f"spread {s:.4f}: {r['reason']} after {r['control_steps']} control steps, max k "
                   f"{r['max_k']:.2f}, slowest step {r['slowest_s']:.3f} s")
    cap = runs[0]["max_substeps"]
    grid = runs[1:]
    ends = {}
    for r in grid:
        ends[r["reason"]] = ends.get(r["reason"], 0) + 1
    lines = report.header(
        "Stiffening: the bounded cost of a control step", args.command,
        f"The resistance patient (reset seed {args.seed}), untreated, at the spread that ended \"error\" before "
        f"(WorkBudgetError: 1,676 substeps per step against a budget of 1,000, control steps up to 2.1 s) and at "
        f"{args.spreads} spreads in [{args.lo}, {args.hi}].  A control step splits each mechanics step into at "
        f"most TherapyConfig.max_substeps = {cap} substeps (MAX_STIFFENING = {MAX_STIFFENING} x guard_substeps); "
        f"a tissue that needs more ends the episode as \"collapse\", charged as a failure.  \"max k\": the "
        f"largest substeps per mechanics step of any control step that ran (the mean over its mechanics steps; "
        f"a collapsing step is put back and not counted); \"slowest step\": the wall time of the slowest "
        f"control step, the collapsing one included; one process.")
    rows = [(f"{r['spread']:.4f}" + (" (known)" if r["case"] == "known" else ""), r["reason"],
             r["control_steps"], f"{r['max_k']:.2f}", f"{r['slowest_s']:.3f}", f"{r['episode_s']:.1f}")
            for r in runs]
    lines += report.table(("spread", "outcome", "control steps", "max k", "slowest step (s)", "episode (s)"), rows)
    lines += ["", f"Outcomes over the {len(grid)} spreads: "
              + ", ".join(f"{k} {v}" for k, v in sorted(ends.items()))
              + f"; \"error\": {ends.get('error', 0)}.  Largest max k: {max(r['max_k'] for r in runs):.2f} "
              f"(bound {cap}); slowest control step: {max(r['slowest_s'] for r in runs):.3f} s."]
    report.write(args.out + "/stiffening.md", lines, echo=True)
    return runs


def main(argv=None):
    return run_study(parse_args(argv))


if __name__ == "__main__":
    main()
