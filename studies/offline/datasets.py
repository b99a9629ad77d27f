"""Make the offline track's datasets: for every task and behaviour policy,
1,000 logged episodes on training patients (Minari format, under
``--root``, default data/offline: not committed), and write the manifest
(episodes, steps, returns, seconds, file sizes and SHA-256 checksums) to
results/offline_manifest.json.  A dataset already listed in the manifest
with its files present and matching checksums is kept (``--force`` makes it
again)."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from agents.behaviour import BEHAVIOURS, behaviour_policy
from tissue_env.cli import parse, parser
from tissue_env.offline import data


def intact(entry, root) -> bool:
    for f in entry.get("files", []):
        p = Path(root) / f["path"]
        if not p.exists() or p.stat().st_size != f["bytes"] or \
                hashlib.sha256(p.read_bytes()).hexdigest() != f["sha256"]:
            return False
    return bool(entry.get("files"))


def clinic(task, behaviour):
    """The policy factory of one behaviour on one task, for :func:`tissue_env.offline.data.make`."""
    tid = data.task_id(task)
    return lambda cfg: behaviour_policy(tid, behaviour, cfg, seed=0)


def parse_args(argv=None):
    ap = parser(__doc__, workers=True)
    ap.add_argument("--root", default="data/offline", help="the datasets' folder (default: data/offline)")
    ap.add_argument("--tasks", nargs="+", default=list(data.TASKS), choices=list(data.TASKS))
    ap.add_argument("--behaviours", nargs="+", default=list(BEHAVIOURS), choices=list(BEHAVIOURS))
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--force", action="store_true", help="make every dataset again")
    return parse(ap, "-m studies.offline.datasets", argv)


def main(argv=None):
    run_study(parse_args(argv))


def run_study(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    man_path = out / "offline_manifest.json"
    old = json.loads(man_path.read_text())["datasets"] if man_path.exists() else {}
    for task in args.tasks:
        for b in args.behaviours:
            did = data.dataset_id(task, b)
            if not args.force and did in old and old[did]["episodes"] == args.episodes and intact(old[did], args.root):
                print(f"{did}: kept ({old[did]['episodes']} episodes, checksums match)")
                continue
            e = data.make(task, b, clinic(task, b), args.root, episodes=args.episodes, workers=args.workers)
            e["command"] = args.command
            data.write_manifest([e], man_path)
            mb = sum(f["bytes"] for f in e["files"]) / 2 ** 20
            print(f"{did}: {e['episodes']} episodes, {e['steps']} steps, return {e['return_mean']:.2f} "
                  f"+- {e['return_std']:.2f}, {e['seconds']:.0f} s on {args.workers} workers, {mb:.1f} MiB")


if __name__ == "__main__":
    main()
