"""Table of the trained models in models/ (from the final.json each training
script writes).  python scripts/training_table.py -> results/training.md"""
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    lines = ["# Trained models", "", "Command: `python scripts/training_table.py` (reads models/*/final.json); "
             "each row's own training command is in its final.json; 2-core AMD EPYC VM. Wall times are "
             "not benchmarks (tests and other studies shared the machine during the PPO and SAC runs); steps "
             "count agent steps (3 agents per env step for the self-play run).", "",
             "| model | algorithm | env | steps | wall time | evaluation (clinicians' mean return) | command |",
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
    (ROOT / "results" / "training.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
