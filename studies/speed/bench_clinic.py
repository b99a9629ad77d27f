"""What the clinic costs: env steps per second of the default task before
and after the therapy-task redesign (one codec, one layout, N types), with
pharmacokinetics, toxicity and biopsies added, and the simulator's step
with and without the mutation branch in its event loop (a git revision
before it, run from a temporary worktree), all interleaved round by round
in fresh processes; medians of the rounds.  Not a test.

    python -m studies.speed.bench_clinic [--rounds 7] [--steps 300] [--before 60aba7c]

Nothing else should run on the machine meanwhile: the report gives the load
average before it started.  Writes results/bench_clinic.md.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli

ROOT = Path(__file__).resolve().parents[2]

ENV_CODE = r"""
import json, sys, time, numpy as np, gymnasium as gym
import tissue_env
kw = json.loads(sys.argv[2])
if kw.pop("clinic", False):
    from tissue_env.envs import PK, Biopsy, Therapy, Toxicity
    kw.update(pk=PK(tau=5.0, ec50=1.0), toxicity=Toxicity(limit=1e6, tau=10.0), observation="biopsy",
              biopsy=Biopsy(every=5, cells=30, delay=1),
              therapies=(Therapy("raise_a0", {"a0": 0.4}, selectivity=0.9, cost=0.05, toxicity=0.01),
                         Therapy("lower_p0", {"p0": -0.4}, selectivity=0.9, cost=0.05, toxicity=0.01)))
    d = 1.0 - np.exp(-1.0 / 5.0)        # the dose whose steady concentration is ec50: effect 0.5, a0_m = 1.0
else:
    d = 0.5                             # raise_a0 0.5: a0_m = 1.0, a neutral mutant
env = gym.make("tissue_env/Therapy-v0", horizon=10**6, f_max=1.0, **kw)
env.reset(seed=0)
a = np.array([d, 0.0], np.float32)
for _ in range(20):
    env.step(a)
n = int(sys.argv[1]); spent = 0.0; s = 0
for _ in range(n):
    t = time.perf_counter()
    _, _, term, trunc, _ = env.step(a)
    spent += time.perf_counter() - t
    if term or trunc:                   # (rare) drift to extinction: reset outside the clock
        s += 1
        env.reset(seed=s)
print(json.dumps({"rate": n / spent}))
"""

SIM_CODE = r"""
import json, sys, time
from tissue_env.sim import Growth
from tissue_env.sim.scenes import Invasion, resident
sc = Invasion(n0=1024, resident=resident("solid"), mutant=resident("solid", a0=0.9), f0=0.2, growth=Growth())
t = sc.build(seed=0)
t.step(200, 0.01)
n = int(sys.argv[1]); c = time.perf_counter()
t.step(n, 0.01)
print(json.dumps({"rate": n * t.n / (time.perf_counter() - c)}))
"""


def _run(code, tree, steps, kw):
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", code, str(steps), json.dumps(kw)], env=env, capture_output=True,
                         text=True, cwd=str(tree), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["rate"]


def parse_args(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=300, help="env steps per timed block (sim: x 5 mechanics steps)")
    ap.add_argument("--before", default="60aba7c", help="git revision before the redesign")
    return cli.parse(ap, "-m studies.speed.bench_clinic", argv)


def run_study(args):
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "before"
        subprocess.run(["git", "worktree", "add", "-q", "--detach", str(old), args.before], cwd=ROOT, check=True)
        try:
            variants = [("default task, before", ENV_CODE, old, {}),
                        ("default task, after", ENV_CODE, ROOT, {}),
                        ("default task + PK, toxicity, biopsy observation", ENV_CODE, ROOT, {"clinic": True}),
                        ("simulator step, before (no mutation branch)", SIM_CODE, old, {}),
                        ("simulator step, after (mutation branch, no rule)", SIM_CODE, ROOT, {})]
            for _, code, tree, kw in variants:     # warm the numba caches of both trees (compiles once)
                _run(code, tree, 5, kw)
            rates = {v[0]: [] for v in variants}
            for r in report.progress(range(args.rounds), "rounds", unit="round"):
                order = variants if r % 2 == 0 else variants[::-1]
                for name, code, tree, kw in order:
                    steps = args.steps if code is ENV_CODE else 5 * args.steps
                    rates[name].append(_run(code, tree, steps, kw))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=False)
    med = {k: float(np.median(v)) for k, v in rates.items()}
    rows = []
    for name, v in rates.items():
        sim = name.startswith("simulator")
        base = rates["simulator step, before (no mutation branch)" if sim else "default task, before"]
        ratios = np.array(v) / np.array(base)          # paired within each round: drift of the VM cancels
        unit = "cell-steps/s" if sim else "env steps/s"
        rows.append([name, f"{med[name]:,.0f} {unit}", f"{min(v):,.0f} - {max(v):,.0f}",
                     f"{np.median(ratios):.3f} ({ratios.min():.2f} - {ratios.max():.2f})"])
    lines = report.header("What the clinic costs", args.command,
                          f"{args.rounds} interleaved rounds (order alternating), each variant a fresh process; env "
                          f"blocks of {args.steps} steps of the default task (100 cells, 100 mechanics steps each, "
                          f"raise_a0 at 0.5), simulator blocks of {5 * args.steps} steps of a 1024-cell invasion "
                          f"with growth; 'before' = git revision {args.before}.  Load average before the start: "
                          f"{load[0]:.2f}.")
    lines += report.table(["variant", "median", "range", "ratio to 'before', median of the rounds' ratios (range)"],
                          rows)
    report.write(Path(args.out) / "bench_clinic.md", lines, echo=True)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
