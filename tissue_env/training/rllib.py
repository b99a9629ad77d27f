"""Train PPO with RLlib on the therapy environments, on a local Ray or a cluster.

    python -m tissue_env.training.rllib [--multiagent] [--tumour] [--preset default] [--iterations 20]
        [--env-runners 2] [--envs-per-runner 1] [--batch 2000] [--address auto] [--num-cpus 2]
        [--out models/rllib_NAME]

Single agent: TherapyEnv (any preset of tissue_env.envs.PRESETS).  Multi-agent
(--multiagent): TherapyParallelEnv through RLlib's ParallelPettingZooEnv;
the clinicians share the policy "clinician", the tumour (--tumour) has its
own policy "tumour" (zero-sum self-play).  --env-runners sets the number of
RLlib EnvRunner actors (each one CPU); --address joins a running cluster
(``ray start --head`` on one node, ``ray start --address=HEAD:6379`` on the
others; see docs/ray.md), without it a local Ray with --num-cpus starts.
Writes <out>/checkpoint/ (RLlib checkpoint) and <out>/progress.json (mean
episode return per iteration, env steps, wall time).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from tissue_env import cli

SCRIPT = "-m tissue_env.training.rllib"


def env_creator(env_config):
    from tissue_env.envs import preset
    from tissue_env.envs.therapy_env import TherapyEnv

    cfg = dict(env_config)
    return TherapyEnv(preset(cfg.pop("preset", "default"), action="symmetric", **cfg))


def pz_creator(env_config):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from tissue_env.envs import preset
    from tissue_env.envs.parallel_env import TherapyParallelEnv

    cfg = dict(env_config)
    tumour = cfg.pop("tumour", False)
    return ParallelPettingZooEnv(TherapyParallelEnv(preset(cfg.pop("preset", "default"), action="symmetric", **cfg),
                                                    tumour=tumour))


def build(args):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    env_config = {"preset": args.preset}
    env_config.update(json.loads(args.env_kwargs))
    cfg = PPOConfig()
    if args.multiagent:
        env_config["tumour"] = args.tumour
        register_env("tissue_env_therapy_pz", pz_creator)
        cfg = cfg.environment("tissue_env_therapy_pz", env_config=env_config)
        policies = {"clinician"} | ({"tumour"} if args.tumour else set())
        cfg = cfg.multi_agent(policies=policies,
                              policy_mapping_fn=lambda agent_id, *a, **k: "tumour" if agent_id == "tumour"
                              else "clinician")
    else:
        register_env("tissue_env_therapy", env_creator)
        cfg = cfg.environment("tissue_env_therapy", env_config=env_config)
    cfg = (cfg.env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=args.envs_per_runner)
           .training(train_batch_size_per_learner=args.batch, minibatch_size=min(128, args.batch), num_epochs=4)
           .debugging(seed=args.seed))
    return cfg.build_algo()


def main(argv=None):
    ap = cli.parser(__doc__, out=None)
    ap.add_argument("--multiagent", action="store_true")
    ap.add_argument("--tumour", action="store_true")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--env-kwargs", default="{}")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--env-runners", type=int, default=2)
    ap.add_argument("--envs-per-runner", type=int, default=1)
    ap.add_argument("--batch", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--address", default=None)
    ap.add_argument("--num-cpus", type=int, default=2)
    ap.add_argument("--out", default=None, help="default: models/rllib_<sa|ma>_<preset>")
    args = cli.parse(ap, SCRIPT, argv)
    try:
        import ray
    except ImportError:
        raise SystemExit("RLlib needs Ray: pip install 'tissue_env[ray]'") from None
    if args.address:
        ray.init(address=args.address, log_to_driver=False)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    out = Path(args.out or f"models/rllib_{'ma' if args.multiagent else 'sa'}_{args.preset}")
    out.mkdir(parents=True, exist_ok=True)
    algo = build(args)
    progress = []
    c0 = time.perf_counter()
    for i in cli.progress(range(args.iterations), "RLlib iterations", unit="iteration"):
        r = algo.train()
        er = r.get("env_runners", {})
        ret = er.get("episode_return_mean")
        if args.multiagent:
            ret = er.get("agent_episode_returns_mean", {}) or ret
        progress.append({"iteration": i + 1, "episode_return_mean": ret,
                         "env_steps": er.get("num_env_steps_sampled_lifetime"), "wall_s": time.perf_counter() - c0})
        cli.say(json.dumps(progress[-1]))
    algo.save(str((out / "checkpoint").resolve()))
    meta = {"multiagent": args.multiagent, "tumour": args.tumour, "preset": args.preset,
            "env_runners": args.env_runners,
            "progress": progress, "command": args.command}
    (out / "progress.json").write_text(json.dumps(meta, indent=1, default=str))
    algo.stop()
    ray.shutdown()
    return meta


if __name__ == "__main__":
    main()
