"""Train the benchmark's RL agents: every algorithm of :data:`PLAN` on every
therapy task, several training seeds each, resumably (one sweep run per
(task, algorithm, seed)).

    python scripts/train/train_zoo.py [--tasks resistance,hidden] [--algos PPO,SAC] [--seeds 0,1,2]
        [--scale 1.0] [--workers 2] [--out models/zoo]

Protocol (the leaderboard's, tissue_env.bench): training episodes draw their
patients from ``TRAIN_SEEDS`` only (:class:`TrainSeeds`), at the ``fast``
fidelity (results/fidelity.md validates it for these tasks' policies);
learning curves are the mean return of each checkpoint on the first
``CURVE_SEEDS`` test seeds at the ``reference`` fidelity, and the
leaderboard evaluates the final model on the full test set at the reference
fidelity.  Budgets (env steps) are fixed per algorithm in :data:`BUDGET`
(times ``--scale``); nothing is tuned on test seeds.

``<algo>-norm`` (``PPO-norm``) is the algorithm behind SB3's VecNormalize on
observations (see :data:`NORM`).

Each run writes ``<out>/<task>/<algo>_s<seed>/final.zip`` and ``final.json``
(algorithm, env id, its fidelity, observation and action spaces, training
seeds, budget, hyper-parameters, wall time, commit, the learning curve);
``agents.load_sb3`` reads both and refuses an env whose spaces differ.
Checkpoints are deleted once their curve point is measured.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from tissue_env.bench import TEST_SEEDS, TRAIN_SEEDS, evaluate, t_interval
from tissue_env.envs import env_id as task_id

from . import cli

SCRIPT = "scripts/train/train_zoo.py"
TASKS = ("resistance", "toxicity", "collateral", "hidden")
PLAN = {"resistance": ("PPO", "SAC", "SelfPlayPPO", "PPO-norm"), "toxicity": ("PPO", "SAC", "PPO-norm"),
        "collateral": ("PPO", "SAC", "PPO-norm"), "hidden": ("PPO", "SAC", "RecurrentPPO", "PPO-norm")}
BUDGET = {"PPO": 60_000, "SAC": 30_000, "RecurrentPPO": 60_000,   # env steps per training run
          "SelfPlayPPO": 120_000,   # agent steps: two agents (clinician, tumour) per env step
          "PPO-norm": 120_000}
# "<algo>-norm": the algorithm behind SB3's VecNormalize (observations only: running mean and variance of each
# observation entry, clipped at +-CLIP_OBS standard deviations; rewards left as they are).  The tasks'
# observations mix entries of very different size and spread (a time fraction, doses in [0, 1], cell areas ~1
# whose phenotype signal is a gap of ~0.1, shape indices ~3.8 whose gap is ~0.05), which raw inputs hide from a
# small network.  The frozen statistics are saved in final.json ("obs_norm") and applied by agents.load_sb3.
NORM = "-norm"
CLIP_OBS = 10.0
# larger budgets trained next to the 1x ones (own labels, e.g. PPOx4), added after the first learning curves
# were still rising (docs/benchmark.md); a plain run of this module trains them too, so that the leaderboard
# regenerates from one command
SCALED = (("toxicity", "PPO", 4.0), ("collateral", "SAC", 2.0))
N_ENVS = 4
CURVE_POINTS = 5
CURVE_SEEDS = 30
TRAIN_FIDELITY = "fast"
REWARD_SCALE = 0.1   # training only: returns of O(100) made O(10) for the value nets; the optimum is unchanged
HYPER = {
    "PPO": dict(n_steps=256, batch_size=128, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
                policy_kwargs={"net_arch": [64, 64]}),
    "SAC": dict(learning_starts=1000, buffer_size=100_000, batch_size=128, learning_rate=1e-3, gamma=0.99,
                train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": [64, 64]}),
    "SelfPlayPPO": dict(n_steps=256, batch_size=128, n_epochs=10, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
                        policy_kwargs={"net_arch": [64, 64]}),
    "RecurrentPPO": dict(n_steps=256, batch_size=128, n_epochs=10, learning_rate=3e-4, gamma=0.99,
                         gae_lambda=0.95, policy_kwargs={"net_arch": [64, 64], "lstm_hidden_size": 64}),
}


class TrainSeeds(gym.Wrapper):
    """Every episode's patient drawn from ``TRAIN_SEEDS`` (with this wrapper's
    own generator, seeded by the first ``reset(seed=...)``), so that no
    training episode meets a test patient."""

    def __init__(self, env, seeds=TRAIN_SEEDS):
        super().__init__(env)
        self.seeds = np.asarray(seeds)
        self.rng = np.random.default_rng(0)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        return self.env.reset(seed=int(self.rng.choice(self.seeds)), options=options)


class SelfPlayClinician:
    """The self-play policy as a single-agent controller for the plain task
    (``TherapyResistance-v0``, Box(0, 1) doses): its observation extended by
    the tumour's offset (0: a tumour that does not adapt) and the clinician's
    indicator, its symmetric action turned into a dose."""

    def __init__(self, model, n_shifts=1, n_agents=2):
        self.model = model
        self.tail = np.concatenate([np.zeros(n_shifts), np.eye(n_agents)[0]]).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs, np.float32)
        ext = np.concatenate([obs, np.broadcast_to(self.tail, obs.shape[:-1] + self.tail.shape)], axis=-1)
        a, _ = self.model.predict(ext, deterministic=deterministic)
        return (np.asarray(a, np.float32) + 1.0) / 2.0, None


def obs_norm(vn):
    """The frozen observation statistics of a VecNormalize (``agents.NormalizedObservations``' arguments)."""
    return {"mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(), "epsilon": float(vn.epsilon),
            "clip_obs": float(vn.clip_obs)}


def normalized_checkpoint(Algo):
    """``load(path)`` for the learning curve of a ``-norm`` run: the checkpoint's model with the statistics
    CheckpointCallback saved next to it (``m_vecnormalize_<steps>_steps.pkl``)."""
    import pickle

    from agents import NormalizedObservations

    def load(p):
        with open(p.with_name(p.name.replace("m_", "m_vecnormalize_").replace(".zip", ".pkl")), "rb") as fh:
            vn = pickle.load(fh)   # our own file, written by this run
        model = Algo.load(p, device="cpu")
        return NormalizedObservations(model, **obs_norm(vn))

    return load


def learning_curve(ckpt, load, env_id, seeds):
    """Mean return (t interval) of every checkpoint under ``ckpt`` (``load(path)`` -> agent) on ``seeds`` at
    the reference fidelity, in step order; the checkpoints are deleted afterwards."""
    curve = []
    for p in sorted(ckpt.glob("m_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1])):
        iv = t_interval([r["return"] for r in evaluate(load(p), env_id, seeds)])
        curve.append({"steps": int(p.stem.split("_")[1]), "mean": iv.mean, "lo": iv.lo, "hi": iv.hi})
    shutil.rmtree(ckpt, ignore_errors=True)
    return curve


def train_self_play(config, seed):
    """SelfPlayPPO: the resistance task's clinician against an adaptive tumour."""
    import supersuit as ss
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback

    from tissue_env.envs import preset

    from .train_multiagent import IndicatedParallelEnv, RestoreTruncation

    torch.set_num_threads(1)
    task, budget = config["task"], int(config["timesteps"])
    env_id = task_id(task)
    out = Path(config["out"]) / task / f"SelfPlayPPO_s{seed}"
    ckpt = out / "checkpoints"
    shutil.rmtree(ckpt, ignore_errors=True)
    ckpt.mkdir(parents=True, exist_ok=True)
    cfg = preset(task, fidelity=TRAIN_FIDELITY, action="symmetric")
    venv = ss.pettingzoo_env_to_vec_env_v1(IndicatedParallelEnv(cfg, tumour=True, seeds=TRAIN_SEEDS))
    venv = RestoreTruncation(ss.concat_vec_envs_v1(venv, N_ENVS // 2, num_cpus=0, base_class="stable_baselines3"))
    venv.seed(seed)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **HYPER["SelfPlayPPO"])
    every = max(1, budget // CURVE_POINTS // N_ENVS)
    c0 = time.perf_counter()
    model.learn(total_timesteps=budget, callback=CheckpointCallback(every, str(ckpt), name_prefix="m"))
    wall = time.perf_counter() - c0
    model.save(out / "final.zip")
    seeds = TEST_SEEDS[:CURVE_SEEDS]
    curve = learning_curve(ckpt, lambda p: SelfPlayClinician(PPO.load(p, device="cpu"), len(cfg.tumour_shifts)),
                           env_id, seeds)
    meta = {"algo": "SelfPlayPPO", "sb3_algo": "PPO", "env": env_id, "task": task, "train_fidelity": TRAIN_FIDELITY,
            "multiagent": "TherapyParallelEnv(tumour=True), shared PPO policy, one-hot agent indicator, "
                          "action='symmetric'", "tumour_shifts": dict(cfg.tumour_shifts),
            "observation_space": "the task's + tumour offsets + 2 indicators", "action_space": "Box(-1, 1, (1,))",
            "seed": seed, "train_seeds": [TRAIN_SEEDS[0], TRAIN_SEEDS[-1]], "timesteps": int(model.num_timesteps),
            "n_envs": N_ENVS // 2, "hyper": HYPER["SelfPlayPPO"], "wall_s": wall, "commit": commit(),
            "curve_seeds": [seeds[0], seeds[-1]], "curve": curve, "torch_threads": 1,
            "curve_note": "clinician's return on the plain task (a tumour that does not adapt); steps are agent "
                          "steps (two per env step)"}
    (out / "final.json").write_text(json.dumps(meta, indent=1))
    return {k: meta[k] for k in ("algo", "task", "seed", "timesteps", "wall_s", "curve")} | {"model": str(out)}


def algorithm(name):
    name = name.removesuffix(NORM)
    if name == "RecurrentPPO":
        import sb3_contrib

        return sb3_contrib.RecurrentPPO, "MlpLstmPolicy"
    import stable_baselines3 as sb3

    return getattr(sb3, name), "MlpPolicy"


def commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def train_one(config, seed):
    """One training run (a sweep run): train, measure the curve, save."""
    if config["algo"] == "SelfPlayPPO":
        return train_self_play(config, seed)
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from tissue_env.envs.therapy_env import make_registered

    torch.set_num_threads(1)
    task, algo, budget = config["task"], config["algo"], int(config["timesteps"])
    env_id = task_id(task)
    label = config.get("label", algo)
    out = Path(config["out"]) / task / f"{label}_s{seed}"
    ckpt = out / "checkpoints"
    shutil.rmtree(ckpt, ignore_errors=True)
    ckpt.mkdir(parents=True, exist_ok=True)
    def make():
        env = Monitor(TrainSeeds(make_registered(env_id, fidelity=TRAIN_FIDELITY)))  # logs unscaled returns
        return gym.wrappers.TransformReward(env, lambda r: REWARD_SCALE * r)

    norm = algo.endswith(NORM)
    venv = DummyVecEnv([make for _ in range(N_ENVS)])
    if norm:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=CLIP_OBS)
    venv.seed(seed)
    Algo, policy = algorithm(algo)
    hyper = HYPER[algo.removesuffix(NORM)]
    model = Algo(policy, venv, seed=seed, device="cpu", verbose=0, **hyper)
    every = max(1, budget // CURVE_POINTS // N_ENVS)
    c0 = time.perf_counter()
    model.learn(total_timesteps=budget, callback=CheckpointCallback(every, str(ckpt), name_prefix="m",
                                                                    save_vecnormalize=norm))
    wall = time.perf_counter() - c0
    model.save(out / "final.zip")
    stats = obs_norm(venv) if norm else None
    venv.close()
    seeds = TEST_SEEDS[:CURVE_SEEDS]
    load = normalized_checkpoint(Algo) if norm else (lambda p: Algo.load(p, device="cpu"))
    curve = learning_curve(ckpt, load, env_id, seeds)
    probe = make_registered(env_id)
    meta = {"algo": algo, "sb3_algo": algo.removesuffix(NORM), "label": label, "env": env_id, "task": task,
            "train_fidelity": TRAIN_FIDELITY,
            "observation_space": repr(probe.observation_space), "action_space": repr(probe.action_space),
            "seed": seed, "train_seeds": [TRAIN_SEEDS[0], TRAIN_SEEDS[-1]], "timesteps": int(model.num_timesteps),
            "n_envs": N_ENVS, "reward_scale": REWARD_SCALE, "hyper": hyper, "obs_norm": stats, "wall_s": wall,
            "commit": commit(),
            "curve_seeds": [seeds[0], seeds[-1]], "curve": curve, "torch_threads": 1}
    (out / "final.json").write_text(json.dumps(meta, indent=1))
    return {k: meta[k] for k in ("algo", "task", "seed", "timesteps", "wall_s", "curve")} | {"model": str(out)}


def runs(tasks, algos, seeds, scale, out):
    """One run per (task, algorithm, seed); a budget other than BUDGET (``scale`` != 1) is its own agent,
    labelled e.g. ``PPOx4`` (its own models and results, next to the 1x ones)."""
    from tissue_env.sweep import Run

    tag = "" if scale == 1 else f"x{scale:g}"
    return [Run(f"{t}-{a}{tag}-s{s}", {"task": t, "algo": a, "label": f"{a}{tag}",
                                         "timesteps": int(BUDGET[a] * scale), "out": str(out)}, s)
            for t in tasks for a in PLAN[t] if a in algos for s in seeds]


def plan(tasks, algos, seeds, scale, out):
    """The runs of one call: :func:`runs` at ``scale``, and at scale 1 also the :data:`SCALED` agents."""
    todo = runs(tasks, algos, seeds, scale, out)
    if scale == 1:
        todo += [r for t, a, k in SCALED if t in tasks and a in algos for r in runs([t], [a], seeds, k, out)]
    return todo


DEFAULT_ALGOS = "PPO,SAC,RecurrentPPO,SelfPlayPPO,PPO-norm"


def main(argv=None):
    from tissue_env.sweep import backend_kwargs, run_sweep

    ap = cli.parser(__doc__, out="models/zoo", workers=True, sweep=True)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--algos", default=DEFAULT_ALGOS)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scale", type=float, default=1.0, help="budget factor (1 = BUDGET)")
    args = cli.parse(ap, SCRIPT, argv)
    tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in tasks if t not in PLAN]
    if bad:
        raise SystemExit(f"--tasks: {bad} unknown; allowed: {list(PLAN)}")
    todo = plan(tasks, args.algos.split(","), [int(s) for s in args.seeds.split(",")], args.scale, args.out)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    res = run_sweep(todo, train_one, Path(args.out) / "runs", workers=args.workers, desc="training",
                    **backend_kwargs(args))
    for k, r in sorted(res.items()):
        if "error" in r:
            print(f"{k}: FAILED {r['error'].splitlines()[-1]}")
        else:
            r = r["result"]
            print(f"{k}: {r['timesteps']} steps in {r['wall_s']:.0f} s; final curve point {r['curve'][-1]['mean']:.1f}")
    return res


if __name__ == "__main__":
    main()
