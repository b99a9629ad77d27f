"""The smoke check of one install of the wheel, run by scripts/install_matrix.sh in a fresh venv outside the
checkout (so that only the installed package can be imported).

    python scripts/install_smoke.py {core,rl,offline,ray,docs,plot,episode} [--out FILE] [--docs-root DIR]
        [--checkout]

- ``core``: Gymnasium's ``check_env`` on every registered id, and matplotlib absent (the checker builds one env
  per listed render mode: "human" must be listed only where it can draw).
- ``rl``: a short PPO on the easy task, saved as final.zip + final.json, then ``agents.load_sb3`` on it.
- ``offline``: two behaviour episodes ("mixture" clinic, toxicity) written as a Minari dataset and read back,
  BC fitted a few steps, FQE a few steps; ``--out`` writes the episodes (for the wheel-against-checkout check).
- ``ray``: a two-trial sweep on Ray's backend.
- ``docs``: ``mkdocs build --strict`` of ``--docs-root`` (the checkout's docs sources, the package from the venv).
- ``plot``: the demo's picture (``render_mode="rgb_array"`` and "human" listed).
- ``episode``: the reference policy's episode on each therapy task's first test patient, written to ``--out``.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHECKOUT = False   # --checkout: the same check on the checkout's editable install (the comparison's other side)


def _installed():
    import tissue_env

    where = Path(tissue_env.__file__).resolve()
    if not CHECKOUT and "site-packages" not in where.parts:
        sys.exit(f"tissue_env was imported from {where}, not from an installed wheel")
    return tissue_env


def core(args):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    _installed()
    from tissue_env.envs import ENV_IDS

    try:
        import matplotlib  # noqa: F401
        sys.exit("core: matplotlib is installed, so this is not the core install")
    except ModuleNotFoundError:
        pass
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        assert "human" not in env.metadata["render_modes"], env_id
        check_env(env.unwrapped, skip_render_check=False)
        env.close()
    print(f"core: check_env passed on {len(ENV_IDS)} ids")


def rl(args):
    import stable_baselines3 as sb3

    _installed()
    from agents import load_sb3
    from tissue_env.envs.therapy_env import make_registered

    env_id = "tissue_env/TherapyEasy-v0"
    env = make_registered(env_id)
    model = sb3.PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, device="cpu", seed=0,
                    policy_kwargs={"net_arch": [16]})
    model.learn(64)
    with tempfile.TemporaryDirectory() as d:
        model.save(Path(d) / "final.zip")
        (Path(d) / "final.json").write_text(json.dumps({"algo": "PPO", "env": env_id}))
        agent = load_sb3(Path(d) / "final.zip", env=env_id)
        obs, _ = env.reset(seed=0)
        a, _ = agent.predict(obs, deterministic=True)
        assert env.action_space.contains(a)
    print("rl: PPO trained 64 steps, saved and loaded by agents.load_sb3")


def _episodes_json(eps):
    return [{k: np.asarray(v).tolist() for k, v in e.items() if k in ("observations", "actions", "rewards")}
            for e in eps]


def offline(args):
    _installed()
    from agents import behaviour_policy
    from tissue_env.offline import data, learners, ope
    from tissue_env.offline.grid import DoseGrid

    task = "toxicity"
    tid = data.task_id(task)
    eps = data.generate(task, lambda cfg: behaviour_policy(tid, "mixture", cfg, seed=0), episodes=2, workers=1,
                        progress=False)
    with tempfile.TemporaryDirectory() as root:
        data.write_dataset(eps, task, "mixture", root)
        ds = data.load(task, "mixture", root)
        assert ds.total_episodes == 2
        for e, src in zip(ds.iterate_episodes(), eps):
            assert np.array_equal(np.asarray(e.rewards), np.asarray(src["rewards"]))
        env = data.make_env(task)
        grid = DoseGrid(env.unwrapped.config)
        flat = data.transitions(ds, grid)
        nets, _meta = learners.fit("bc", flat, grid.n, grid.k, steps=5, log_every=5,
                                   hyper={"hidden": 8, "batch": 8})
        logged = ope.episodes(ds)
        probs = [np.full((len(e["action"]), grid.n), 1.0 / grid.n) for e in logged]
        values, _, _ = ope.fqe(logged, [probs], grid.n, steps=5, hidden=8, batch=8)
        assert np.all(np.isfinite(values))
    if args.out:
        Path(args.out).write_text(json.dumps(_episodes_json(eps)))
    print("offline: 2 episodes written and read back as a Minari dataset, BC and FQE ran")


def _square(x):
    return {"y": x * x}


def ray_(args):
    _installed()
    from tissue_env.sweep import Run, run_sweep

    with tempfile.TemporaryDirectory() as d:
        res = run_sweep([Run(f"t{i}", {"x": i}, i) for i in range(2)], lambda config, seed: _square(config["x"]),
                        Path(d) / "runs", backend="ray", workers=2, progress=False)
        got = sorted(r["result"]["y"] for r in res.values())
        assert got == [0, 1], res
    print("ray: a two-trial sweep ran on Ray")


def docs(args):
    _installed()
    root = Path(args.docs_root)
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(root / "mkdocs.yml"),
                            "-d", d], capture_output=True, text=True)
        if r.returncode:
            sys.exit(f"docs: mkdocs build --strict failed:\n{r.stderr[-3000:]}")
    print("docs: mkdocs build --strict passed")


def plot(args):
    import gymnasium as gym

    _installed()
    env = gym.make("tissue_env/Therapy-v0", render_mode="rgb_array", horizon=3)
    assert "human" in env.metadata["render_modes"]
    env.reset(seed=0)
    env.step(np.ones(env.action_space.shape, np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with tempfile.TemporaryDirectory() as d:
        plt.imsave(Path(d) / "final.png", frame)
        assert (Path(d) / "final.png").stat().st_size > 0
    print(f"plot: the demo's picture drawn ({frame.shape})")


def episode(args):
    _installed()
    from agents import reference_policy
    from tissue_env.envs.catalog import THERAPY_TASKS, task_id
    from tissue_env.envs.therapy_env import make_registered
    from tissue_env.evaluation import TEST_SEEDS, run_episode

    out = {}
    for task in THERAPY_TASKS:
        env = make_registered(task_id(task))
        rec = run_episode(env, reference_policy(task_id(task), env.config), TEST_SEEDS[0])
        out[task] = {k: rec[k] for k in ("return", "outcome", "steps", "dose")}
    Path(args.out).write_text(json.dumps(out, sort_keys=True))
    print(f"episode: {out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("check", choices=("core", "rl", "offline", "ray", "docs", "plot", "episode"))
    ap.add_argument("--out", help="where offline/episode write what they compare")
    ap.add_argument("--docs-root", help="the checkout (mkdocs.yml, docs/) for the docs check")
    ap.add_argument("--checkout", action="store_true", help="run on the checkout's install (for the comparison)")
    args = ap.parse_args()
    global CHECKOUT
    CHECKOUT = args.checkout
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    {"core": core, "rl": rl, "offline": offline, "ray": ray_, "docs": docs, "plot": plot,
     "episode": episode}[args.check](args)


if __name__ == "__main__":
    main()
