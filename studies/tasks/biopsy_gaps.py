"""What a biopsy says about the hidden phenotype at each lesion size, and when
(results/biopsy_gaps.md).

    python -m studies.tasks.biopsy_gaps [--sizes 100,400,1600] [--n 20] [--biopsies 4] [--steps 10]
        [--valid 0]

The hidden-phenotype task's reference policy (``agents.PhenotypeInference``)
calls a patient's mutant "a0" when the mutant-minus-resident mean area gap of
its biopsies is below a cut, and it reads the biopsies taken before it first
doses; it doses as soon as it has read one.  On the first ``--n`` training
patients (``SPLITS["train"]``, never validation or test ones) at each size,
untreated, reference fidelity, this study records:

- the gap of each of the first ``--biopsies`` biopsies with mutant cells (the
  agent's own observation: 30 sampled cells, 5 % morphology noise, the first
  taken at reset and read one control step later) with the step it was read at;
- the exact gap over every cell of the tissue at reset and after each of the
  first ``--steps`` control steps, the mean per phenotype: the relaxation of
  the mutant's area after the warm-up, free of sampling noise;
- the share of patients each reading calls right: the default (the biopsy
  taken at reset, cut 0.06) and ``skip=k`` (the ``k+1``-th biopsy with mutant
  cells alone, the one the agent reads with ``skip=k``) at each cut of
  ``--cuts``.

It is the diagnostic behind the reference's ``skip`` option (chosen per size
on the same training patients by ``studies.tasks.size_reference``).
``--valid N``: at 100 cells, the size the benchmark's reference is set at,
the reference with its defaults and with :data:`READING` (the reading the
size study chose at 400 and 1,600 cells) on the first N validation patients,
paired: does the later reading help where the default one works?
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from studies import report
from studies.tasks.sizes import parse_sizes
from tissue_env import cli
from tissue_env._files import write_json
from tissue_env.envs import TASK_SIZES

SCRIPT = "-m studies.tasks.biopsy_gaps"
# the reading studies.tasks.size_reference chose for 400 and 1,600 cells (results/size_reference.md)
READING = {"skip": 1, "cut": -0.05, "margin": 0.3}


def exact_gap(tissue):
    """Mean area of the mutant's cells minus the residents', over every cell (NaN without mutant cells).

    :param tissue: the env core's tissue.
    :returns: the gap.
    """
    a, ct = tissue.areas(), tissue.cell_types
    return float(a[ct == 1].mean() - a[ct == 0].mean()) if (ct == 1).any() else float("nan")


def patient(env, seed, biopsies, steps):
    """One untreated patient: its variant, the biopsy gaps ``[(step, gap)]`` and the exact gaps per step.

    :param env: the task's env (``make_registered``).
    :param seed: the patient's seed.
    :param biopsies: how many biopsies with mutant cells to read.
    :param steps: control steps of exact gaps (after the one at reset).
    :returns: ``{"seed", "variant", "biopsies", "exact"}``.
    """
    from tissue_env.envs.layout import obs_layout

    ix = obs_layout(env.unwrapped.config).index
    obs, info = env.reset(seed=int(seed))
    core = env.unwrapped.core
    read, exact, t = [], [exact_gap(core.tissue)], 0
    while len(read) < biopsies or t < steps:
        if obs[ix["biopsy_new"]] > 0.5 and obs[ix["biopsy_f_m"]] > 0 and obs[ix["biopsy_area_r"]] > 0 \
                and len(read) < biopsies:
            read.append((t, float(obs[ix["biopsy_area_m"]] - obs[ix["biopsy_area_r"]])))
        obs, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        t += 1
        if t <= steps:
            exact.append(exact_gap(core.tissue))
        if term or trunc:
            break
    return {"seed": int(seed), "variant": core.patient.variant, "biopsies": read, "exact": exact}


def calls(pats, skip, cut):
    """How many patients a reading calls right, of those it can read.

    :param pats: the patients (:func:`patient`).
    :param skip: biopsies with mutant cells ignored before the one read.
    :param cut: the gap below which the call is "a0".
    :returns: ``(right, read)``.
    """
    got = [("a0" if p["biopsies"][skip][1] < cut else "p0") == p["variant"] for p in pats
           if len(p["biopsies"]) > skip]
    return sum(got), len(got)


def parse_args(argv=None):
    """The command line.

    :param argv: the arguments (None: the process's).
    :returns: the parsed arguments (``sizes`` a list, ``cuts`` a list of floats).
    """
    ap = cli.parser(__doc__)
    ap.add_argument("--sizes", default="100,400,1600", help="comma-separated lesion sizes")
    ap.add_argument("--n", type=int, default=20, help="the first N training patients")
    ap.add_argument("--biopsies", type=int, default=4, help="biopsies with mutant cells read per patient")
    ap.add_argument("--steps", type=int, default=10, help="control steps of exact gaps after reset")
    ap.add_argument("--cuts", default="-0.05,-0.02,0.03,0.06", help="comma-separated cuts of the readings")
    ap.add_argument("--valid", type=int, default=0, help="validation patients of the return check at 100 cells")
    args = cli.parse(ap, SCRIPT, argv)
    args.sizes = parse_sizes(ap, args.sizes, TASK_SIZES)
    for name, lo in (("n", 1), ("biopsies", 2), ("steps", 1), ("valid", 0)):
        if getattr(args, name) < lo:
            ap.error(f"--{name} = {getattr(args, name)}: allowed: an integer >= {lo}")
    try:
        args.cuts = [float(x) for x in args.cuts.split(",")]
    except ValueError:
        ap.error(f"--cuts = {args.cuts!r}: allowed: comma-separated numbers")
    return args


def valid_check(n):
    """The reference with its defaults and with :data:`READING` at 100 cells on the first ``n`` validation
    patients.

    :param n: the number of validation patients.
    :returns: ``{"default": records, "reading": records}`` (``tissue_env.evaluation.run_episode``).
    """
    from agents import reference_policy
    from tissue_env.envs import size_id
    from tissue_env.evaluation import SPLITS, evaluate

    sid, seeds = size_id("hidden", 100), list(SPLITS["valid"][:n])
    return {name: evaluate(lambda c, kw=kw: reference_policy(sid, c, **kw), sid, seeds)
            for name, kw in (("default", {}), ("reading", READING))}


def _spread(xs):
    return f"{np.mean(xs):+.3f} [{np.min(xs):+.3f}, {np.max(xs):+.3f}]" if len(xs) else "-"


def main(argv=None):
    """Run the study and write ``<out>/biopsy_gaps.md`` and ``.json``.

    :param argv: the arguments (None: the process's).
    :returns: ``{size: [patients]}`` (:func:`patient`).
    """
    from tissue_env.envs import size_id
    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.evaluation import SPLITS

    args = parse_args(argv)
    seeds = list(SPLITS["train"][:args.n])
    got = {}
    for n in args.sizes:
        env = make_registered(size_id("hidden", n))
        got[n] = [patient(env, s, args.biopsies, args.steps) for s in seeds]
    gap_rows, exact_rows, call_rows = [], [], []
    for n, pats in got.items():
        for v in ("a0", "p0"):
            mine = [p for p in pats if p["variant"] == v]
            cells = [_spread([p["biopsies"][k][1] for p in mine if len(p["biopsies"]) > k])
                     for k in range(args.biopsies)]
            when = [f"{np.mean([p['biopsies'][k][0] for p in mine if len(p['biopsies']) > k]):.0f}"
                    if any(len(p["biopsies"]) > k for p in mine) else "-" for k in range(args.biopsies)]
            gap_rows.append([n, v, len(mine), *cells, " / ".join(when)])
            ex = np.array([p["exact"] + [np.nan] * (args.steps + 1 - len(p["exact"])) for p in mine])
            exact_rows.append([n, v, *(f"{x:+.3f}" for x in np.nanmean(ex, axis=0))])
        row = [n, "{}/{}".format(*calls(pats, 0, 0.06))]
        for skip in (1, 2):
            row += ["{}/{}".format(*calls(pats, skip, c)) for c in args.cuts]
        call_rows.append(row)
    lines = report.header(
        "The biopsy's area gap by lesion size: what the hidden-phenotype reference reads, and when",
        args.command,
        f"The first {args.n} training patients (`SPLITS['train']`), untreated, reference fidelity, the same seeds "
        "at every size. Gap: the mutant's mean cell area minus the residents' (areas in units of the preferred "
        "area). Biopsy k: the k-th biopsy with mutant cells the agent observes (30 sampled cells, 5 % "
        "morphology noise, one taken every 5 control steps, the first at reset, each read one control step "
        "after it is taken): mean [min, max] over the patients, and the mean control step it is read at.")
    lines += report.table(["n0", "phenotype", "patients", *(f"biopsy {k + 1}" for k in range(args.biopsies)),
                           "read at step"], gap_rows)
    lines += ["", "The exact gap over every cell, the mean over the phenotype's patients, at reset (step 0) and "
              "after each control step: how fast the mutant's area settles after the warm-up.", ""]
    lines += report.table(["n0", "phenotype", *(f"step {t}" for t in range(args.steps + 1))], exact_rows)
    lines += ["", "Patients called right: the default reading (the biopsy taken at reset, cut 0.06: the agent's "
              "defaults), and the k+1-th biopsy with mutant cells alone (`skip=k`) at each cut.", ""]
    lines += report.table(["n0", "default", *(f"skip {k}, cut {c:g}" for k in (1, 2) for c in args.cuts)],
                          call_rows)
    check = valid_check(args.valid) if args.valid else None
    if check:
        from tissue_env.evaluation import outcomes, paired, returns, t_interval

        d, r = check["default"], check["reading"]
        lines += ["", f"At 100 cells on the first {args.valid} validation patients, reference fidelity: the "
                  f"reference with its defaults {t_interval(returns(d))} ({outcomes(d)}), with `{READING}` "
                  f"{t_interval(returns(r))} ({outcomes(r)}); the later reading - the default one, paired: "
                  f"{paired(r, d)}."]
    out = Path(args.out)
    report.write(out / "biopsy_gaps.md", lines)
    write_json(out / "biopsy_gaps.json", {"command": args.command, "seeds": [int(s) for s in seeds],
                                          "patients": {str(n): p for n, p in got.items()},
                                          "valid_check": check})
    print("\n".join(lines))
    return got


if __name__ == "__main__":
    main()
