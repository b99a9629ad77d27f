"""Table of the trained models in models/ (from the final.json each training
script writes).  python scripts/train/training_table.py -> results/training.md"""
from __future__ import annotations

import json
from pathlib import Path

from tissue_env.studies import cli, report

SCRIPT = "scripts/train/training_table.py"
ROOT = Path(__file__).resolve().parents[2]


def parse_args(argv=None):
    return cli.parse(cli.parser(__doc__, out=None), SCRIPT, argv)


def run_study(args):
    lines = report.header("Trained models", args.command,
                          "Reads models/*/final.json; each row's own training command is in its final.json; "
                          "trained on a 2-core AMD EPYC VM. Wall times are not benchmarks (tests and other studies "
                          "shared the machine during the PPO and SAC runs); steps count agent steps "
                          "(3 agents per env step for the self-play run).")
    lines += ["| model | algorithm | env | steps | wall time | evaluation (clinicians' mean return) | command |",
              "|---|---|---|---|---|---|---|"]
    for p in sorted(ROOT.glob("models/*/final.json")):
        m = json.loads(p.read_text())
        if "eval_mean_return" in m:
            ev = f"{m['eval_mean_return']:+.2f} +- {m['eval_std_return']:.2f} ({m['eval_episodes']} episodes)"
        else:
            ev = (f"{m['clinician_return_trained'][0]:+.2f} trained vs {m['clinician_return_no_dose'][0]:+.2f} "
                  f"with no dose, against the trained tumour")
        lines.append(f"| {p.parent.name} | {m['algo']} | {m['env']} | {m['timesteps']} | {m['wall_s']:.0f} s | {ev} | "
                     f"`{m['command']}` |")
    report.write(ROOT / "results" / "training.md", lines, echo=True)


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
