"""Train a Stable-Baselines3 agent on a registered therapy environment.

    python -m tissue_env.training.sb3 --algo PPO --env tissue_env/TherapySymmetric-v0 --timesteps 200000 \
        [--n-envs 2] [--vec native|subproc|dummy] [--eval-freq 5000] [--eval-episodes 5] [--checkpoint-freq 20000]
        [--env-kwargs '{"n0": 100}'] [--algo-kwargs '{"n_steps": 256}'] [--seed 0] [--out models/NAME]
        [--resume models/NAME/checkpoints/rl_model_20000_steps.zip] [--no-progress]
        [--patients train|valid|test|any] [--eval-patients valid] [--reward-scale 1.0] [--norm-obs]
        [--torch-threads 1]

Any SB3 algorithm by name (PPO, SAC, A2C, TD3, DDPG; DQN needs a Discrete id
such as TherapyDiscrete-v0).  Vectorised by default with
``tissue_env.envs.sb3.NativeVecEnv`` (``native``: the package's own vector env,
this process plus worker processes, 1.6-1.7x a single env on 2 cores against
SubprocVecEnv's ~1.3x: results/bench_env.md), or SB3's own vec envs
(``subproc`` = one process per env, ``dummy`` = all in this process).  Writes, under ``--out``:
``tb/`` (TensorBoard logs: ``tensorboard --logdir models/NAME/tb``),
``checkpoints/`` (every ``--checkpoint-freq`` steps, with the replay buffer for
off-policy algorithms), ``eval/`` (EvalCallback: mean return every
``--eval-freq`` steps; the best model as ``best_model.zip``), and
``final.zip`` with ``final.json`` (algorithm, env id, kwargs, timesteps,
wall time, evaluation), which ``agents.load_sb3("models/NAME/final.zip")``
loads.  ``--resume`` continues from a checkpoint: the step counter, the
optimiser state, (off-policy) the replay buffer and (``--norm-obs``) the
normalisation statistics carry on.

The benchmark's protocol by default: training episodes draw their patients
from the training split (``--patients train``: the env option
``patients="train"``, tissue_env.envs.patients), the evaluation callback
(curves, ``best_model.zip``) plays validation patients (``--eval-patients
valid``), never test patients.  ``--reward-scale`` multiplies training
rewards (the zoo uses 0.1; evaluation reports unscaled returns);
``--norm-obs`` trains behind SB3's ``VecNormalize`` on observations (clip
10), saved as ``vecnormalize.pkl`` beside ``final.zip`` and as ``obs_norm``
in ``final.json`` (``agents.load_sb3`` applies it).  ``--torch-threads``
(default 1, or ``$TISSUE_TORCH_THREADS``): torch's intra-op threads, kept
to one so that the env lanes keep their cores (tissue_env.training); the
count used is in ``final.json``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from tissue_env import cli

SCRIPT = "-m tissue_env.training.sb3"


def build(args):
    import gymnasium as gym
    import stable_baselines3 as sb3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import tissue_env  # noqa: F401

    if not hasattr(sb3, args.algo):
        raise SystemExit(f"--algo {args.algo!r}: not an algorithm of stable_baselines3 (PPO, SAC, A2C, TD3, DDPG, DQN)")
    env_kwargs = json.loads(args.env_kwargs)
    eval_kwargs = dict(env_kwargs)
    if args.patients != "any":
        env_kwargs.setdefault("patients", args.patients)
    if args.eval_patients != "any":
        eval_kwargs["patients"] = args.eval_patients
    gym.spec(args.env)  # fails early, with gymnasium's message, on an unknown id
    # "module:id" makes each SubprocVecEnv worker import tissue_env (and so register the ids) itself
    env_id = args.env if ":" in args.env else f"tissue_env:{args.env}"
    from tissue_env.envs.sb3 import make_sb3_vec_env

    if args.vec == "native":
        venv = make_sb3_vec_env(args.env.split(":")[-1], n_envs=args.n_envs, seed=args.seed, env_kwargs=env_kwargs)
    else:
        vec_cls = SubprocVecEnv if (args.vec == "subproc" and args.n_envs > 1) else DummyVecEnv
        venv = make_vec_env(env_id, n_envs=args.n_envs, seed=args.seed, env_kwargs=env_kwargs, vec_env_cls=vec_cls)
    # the evaluation env is built like the training env (one env), so that wrappers (and VecNormalize's
    # statistics) line up
    if args.vec == "native":
        eval_env = make_sb3_vec_env(args.env.split(":")[-1], n_envs=1, seed=args.seed + 10_000,
                                    env_kwargs=eval_kwargs, workers=1)
    else:
        eval_env = make_vec_env(env_id, n_envs=1, seed=args.seed + 10_000, env_kwargs=eval_kwargs)
    if args.reward_scale != 1.0:
        from tissue_env.training import VecScaleReward

        # outside the monitors (returns logged and evaluated stay unscaled); the eval env is wrapped alike so that
        # VecNormalize's statistics sync between the two
        venv, eval_env = VecScaleReward(venv, args.reward_scale), VecScaleReward(eval_env, args.reward_scale)
    if args.norm_obs:
        from stable_baselines3.common.vec_env import VecNormalize

        if args.resume and _vecnormalize_of(args.resume).exists():
            venv = VecNormalize.load(str(_vecnormalize_of(args.resume)), venv)
        else:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=CLIP_OBS)
        eval_env = VecNormalize(eval_env, norm_obs=True, norm_reward=False, clip_obs=CLIP_OBS, training=False)
    return getattr(sb3, args.algo), venv, eval_env, env_kwargs


CLIP_OBS = 10.0


def _vecnormalize_of(checkpoint):
    """CheckpointCallback's statistics file beside ``rl_model_<n>_steps.zip``."""
    c = Path(checkpoint)
    return c.with_name(c.name.replace("model_", "model_vecnormalize_")).with_suffix(".pkl")


def train(args):
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    from tissue_env.training import torch_threads

    threads = torch_threads(args.torch_threads)   # before any torch work: the env lanes keep their cores
    Algo, venv, eval_env, env_kwargs = build(args)
    out = Path(args.out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    algo_kwargs = json.loads(args.algo_kwargs)
    if args.resume:
        model = Algo.load(args.resume, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        resume = Path(args.resume)
        rb = resume.with_name(resume.name.replace("model_", "model_replay_buffer_")).with_suffix(".pkl")
        if hasattr(model, "load_replay_buffer") and rb.exists():
            model.load_replay_buffer(rb)
        print(f"resumed from {args.resume} at {model.num_timesteps} steps")
    else:
        image = len(venv.observation_space.shape or ()) == 3
        policy = {"Dict": "MultiInputPolicy"}.get(type(venv.observation_space).__name__,
                                                  "CnnPolicy" if image else "MlpPolicy")
        model = Algo(policy, venv, seed=args.seed, device="cpu",
                     tensorboard_log=str(out / "tb"), verbose=0, **algo_kwargs)
    cbs = [CheckpointCallback(save_freq=max(1, args.checkpoint_freq // args.n_envs), save_path=str(out / "checkpoints"),
                              save_replay_buffer=True, save_vecnormalize=args.norm_obs)]
    if args.eval_freq > 0:
        cbs.append(EvalCallback(eval_env, n_eval_episodes=args.eval_episodes,
                                eval_freq=max(1, args.eval_freq // args.n_envs), log_path=str(out / "eval"),
                                best_model_save_path=str(out / "eval"), deterministic=True, verbose=0))
    start = model.num_timesteps
    c0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=CallbackList(cbs), progress_bar=not args.no_progress,
                reset_num_timesteps=not args.resume, tb_log_name=args.algo)
    wall = time.perf_counter() - c0
    model.save(out / "final.zip")
    stats = None
    if args.norm_obs:
        from stable_baselines3.common.vec_env import sync_envs_normalization

        from tissue_env.training import obs_norm

        venv.save(str(out / "vecnormalize.pkl"))
        sync_envs_normalization(venv, eval_env)
        stats = obs_norm(venv)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
    meta = {"algo": args.algo, "env": args.env, "env_kwargs": env_kwargs, "algo_kwargs": algo_kwargs,
            "timesteps": int(model.num_timesteps), "n_envs": args.n_envs, "seed": args.seed, "wall_s": wall,
            "env_steps_per_s": (model.num_timesteps - start) / wall if wall > 0 else None,
            "torch_threads": threads, "patients": env_kwargs.get("patients"),
            "eval_patients": args.eval_patients, "reward_scale": args.reward_scale, "obs_norm": stats,
            "eval_mean_return": float(mean), "eval_std_return": float(std), "eval_episodes": args.eval_episodes,
            "command": args.command}
    (out / "final.json").write_text(json.dumps(meta, indent=1))
    venv.close()
    eval_env.close()
    print(f"{args.algo} on {args.env}: {model.num_timesteps} steps in {wall:.0f} s; "
          f"eval return {mean:.2f} +- {std:.2f}; "
          f"saved {out / 'final.zip'}")
    return meta


def parser():
    ap = cli.parser(__doc__, out=None)
    ap.add_argument("--algo", default="PPO")
    ap.add_argument("--env", default="tissue_env/TherapySymmetric-v0")
    ap.add_argument("--timesteps", type=int, default=200_000)
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--vec", choices=["native", "subproc", "dummy"], default="native")
    ap.add_argument("--eval-freq", type=int, default=5000)
    ap.add_argument("--eval-episodes", type=int, default=5)
    ap.add_argument("--checkpoint-freq", type=int, default=20_000)
    ap.add_argument("--env-kwargs", default="{}")
    ap.add_argument("--algo-kwargs", default="{}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--resume", default=None)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--patients", default="train", choices=["train", "valid", "test", "any"],
                    help="the split training episodes draw their patients from ('any': the seeds as given)")
    ap.add_argument("--eval-patients", default="valid", choices=["train", "valid", "test", "any"],
                    help="the split of the evaluation callback's episodes (curves, best_model.zip)")
    ap.add_argument("--reward-scale", type=float, default=1.0, help="training rewards times this (zoo: 0.1)")
    ap.add_argument("--norm-obs", action="store_true", help="train behind VecNormalize on observations")
    ap.add_argument("--torch-threads", type=int, default=None,
                    help="torch intra-op threads (default: $TISSUE_TORCH_THREADS or 1: the env lanes keep the cores)")
    return ap


def main(argv=None):
    args = cli.parse(parser(), SCRIPT, argv)
    if args.out is None:
        args.out = f"models/{args.algo.lower()}_{args.env.split('/')[-1].lower()}"
    if args.n_envs < 1 or args.timesteps < 1:
        raise SystemExit("--n-envs and --timesteps must be >= 1")
    if not (args.reward_scale > 0 and args.reward_scale < float("inf")):
        raise SystemExit(f"--reward-scale {args.reward_scale!r}: allowed a real number in (0, inf)")
    return train(args)


if __name__ == "__main__":
    main()
