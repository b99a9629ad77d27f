"""Train the offline learners (behaviour cloning, CQL, IQL, TD3+BC:
tissue_env/offline/learners.py) on every dataset of
``python -m studies.offline.datasets``, one torch thread per worker; each
model goes to models/offline/<task>/<learner>-<behaviour>/ (policy.pt and
final.json: the task id, the behaviour that made the data, the dataset id,
the observation statistics, the grid, the hyper-parameters, the loss log,
the seconds and the commit).  A model whose final.json already records the
same dataset checksum and steps, and whose folder loads (``agents.load_offline``:
every field and tensor checked) with the policy.pt it records (SHA-256), is
kept (``--force`` trains it again); an unreadable final.json or a policy.pt
that is not the one it records is trained again, with a line saying why.
Both files are written atomically, policy.pt first: a kill leaves the old
model or a new policy.pt that its final.json does not record.  Every dataset
is checked against the manifest's checksums (or its own) before it is read."""
from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

from agents.behaviour import BEHAVIOURS
from tissue_env.cli import parse, parser
from tissue_env.offline import data
from tissue_env.offline.learners import HYPER, LEARNERS, fit, policy_net

STEPS = 10000
HIDDEN = 128


def commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def checksum(task, behaviour, manifest):
    e = manifest.get(data.dataset_id(task, behaviour), {})
    return ",".join(f["sha256"][:16] for f in e.get("files", []) if f["path"].endswith(".hdf5"))


def sha256(p) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def kept(folder, task, sha, steps, hidden):
    """Why the model in ``folder`` must be trained (again), or None when it is kept: its final.json is read and
    matches (dataset checksum, steps, hidden units), and the folder loads (``agents.load_offline``) with the
    policy.pt its final.json records.

    :param folder: the model folder.
    :param task: the task name.
    :param sha: the dataset's checksum as :func:`checksum` gives it.
    :param steps: the gradient steps asked for.
    :param hidden: the hidden units asked for.
    :returns: None, or a reason (a string).
    """
    import agents

    f = Path(folder) / "final.json"
    if not f.exists():
        return "new"
    try:
        old = json.loads(f.read_text())
    except (OSError, ValueError) as e:
        return f"{f} is unreadable ({type(e).__name__}): trained again"
    if not isinstance(old, dict):
        return f"{f} holds a JSON {type(old).__name__}: trained again"
    if old.get("dataset_sha256") != sha or old.get("steps") != steps or old.get("hidden") != hidden:
        return "another dataset, steps or hidden units"
    pt = Path(folder) / "policy.pt"
    if "policy_sha256" in old and (not pt.is_file() or sha256(pt) != old["policy_sha256"]):
        return f"{pt} is not the one {f} records (truncated, or a kill between the two writes): trained again"
    try:
        agents.load_offline(folder, env=data.make_env(task))
    except agents.ModelFileError as e:
        return f"{str(e)[:300]}: trained again"
    return None


def model_dir(models, task, learner, behaviour):
    return Path(models) / data.task_name(task) / f"{learner}-{behaviour}"


def train_one(job):
    import torch

    from tissue_env._files import atomic_path, write_text
    from tissue_env.offline.grid import DoseGrid

    task, behaviour, learner, root, models, steps, seed, sha, hidden, manifest = job
    ds = data.load(task, behaviour, root, manifest=manifest)
    env = data.make_env(task)
    grid = DoseGrid(env.unwrapped.config)
    tr = data.transitions(ds, grid)
    nets, meta = fit(learner, tr, grid.n, grid.k, steps=steps, seed=seed, hyper={"hidden": hidden})
    out = model_dir(models, task, learner, behaviour)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "policy.pt") as tmp:
        torch.save(policy_net(learner, nets).state_dict(), tmp)
    final = {"schema": "tissue_env.offline_model/1", "task_id": data.task_id(task), "learner": learner,
             "behaviour": behaviour, "dataset_id": data.dataset_id(task, behaviour), "dataset_sha256": sha,
             "dataset_episodes": int(ds.total_episodes), "fidelity": data.FIDELITY,
             "grid_levels": grid.n_levels, "hidden": hidden, "commit": commit(),
             "policy_sha256": sha256(out / "policy.pt"), **meta}
    write_text(out / "final.json", json.dumps(final, indent=1) + "\n")
    env.close()
    return f"{out}: {meta['seconds']:.0f} s, {meta['n_transitions']} transitions"


def parse_args(argv=None):
    ap = parser(__doc__, workers=True, out=None)
    ap.add_argument("--root", default="data/offline", help="the datasets' folder (default: data/offline)")
    ap.add_argument("--models", default="models/offline")
    ap.add_argument("--manifest", default="results/offline_manifest.json")
    ap.add_argument("--tasks", nargs="+", default=list(data.TASKS), choices=list(data.TASKS))
    ap.add_argument("--behaviours", nargs="+", default=list(BEHAVIOURS), choices=list(BEHAVIOURS))
    ap.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    ap.add_argument("--steps", type=int, default=STEPS, help=f"gradient steps per learner (default {STEPS})")
    ap.add_argument("--hidden", type=int, default=HIDDEN, help=f"hidden units per layer (default {HIDDEN})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--force", action="store_true")
    return parse(ap, "-m studies.offline.train", argv)


def main(argv=None):
    run_study(parse_args(argv))


def run_study(args):
    man = json.loads(Path(args.manifest).read_text())["datasets"] if Path(args.manifest).exists() else {}
    jobs = []
    for task in args.tasks:
        for b in args.behaviours:
            sha = checksum(task, b, man)
            for lr in args.learners:
                folder = model_dir(args.models, task, lr, b)
                if not args.force:
                    why = kept(folder, task, sha, args.steps, args.hidden)
                    if why is None:
                        print(f"{folder}: kept")
                        continue
                    if why.endswith("trained again"):
                        print(f"{folder}: {why}")
                jobs.append((task, b, lr, args.root, args.models, args.steps, args.seed, sha, args.hidden,
                             args.manifest))
    jobs.sort(key=lambda j: j[2] not in ("iql", "td3bc"))   # the slow learners first: the pool ends together
    if args.workers <= 1:
        for j in jobs:
            print(train_one(j), flush=True)
    else:
        from tissue_env._workers import fork_pool

        with fork_pool(args.workers, maxtasksperchild=4) as pool:
            for line in pool.imap_unordered(train_one, jobs):
                print(line, flush=True)
    print(f"{len(jobs)} trained; hyper-parameters {dict(HYPER, hidden=args.hidden)}; {args.steps} steps")


if __name__ == "__main__":
    main()
