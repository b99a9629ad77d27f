"""The resistance task's self-play run of the zoo (``SelfPlayPPO``): one shared PPO policy plays the
clinician and an adaptive tumour (:mod:`tissue_env.training.multiagent`), and :class:`SelfPlayClinician`
scores its clinician on the plain task.  Run by :func:`tissue_env.training.zoo.train_one`."""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from tissue_env.evaluation import evaluate, t_interval


class SelfPlayClinician:
    """The self-play policy as a single-agent controller for the plain task
    (``TherapyResistance-v0``, Box(0, 1) doses): its observation extended by
    the tumour's offset (0: a tumour that does not adapt) and the clinician's
    indicator, its symmetric action turned into a dose.

    :param model: the self-play PPO model.
    :param n_shifts: the tumour's offsets in the observation (zeros here).
    :param n_agents: the agents of the game (the clinician's one-hot indicator).
    """

    def __init__(self, model, n_shifts=1, n_agents=2):
        self.model = model
        self.tail = np.concatenate([np.zeros(n_shifts), np.eye(n_agents)[0]]).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """SB3's predict on the plain task's observation.

        :param obs: one observation or a batch.
        :param state: unused (no memory).
        :param episode_start: unused.
        :param deterministic: the model's deterministic action.
        :returns: ``(doses in [0, 1], None)``.
        """
        obs = np.asarray(obs, np.float32)
        ext = np.concatenate([obs, np.broadcast_to(self.tail, obs.shape[:-1] + self.tail.shape)], axis=-1)
        a, _ = self.model.predict(ext, deterministic=deterministic)
        return (np.asarray(a, np.float32) + 1.0) / 2.0, None


def train_self_play(config, seed):
    """SelfPlayPPO: the resistance task's clinician against an adaptive tumour.

    :param config: the sweep run's config (``timesteps``, ``out``, ``task``).
    :param seed: the training seed.
    :returns: the sweep result (algorithm, task, seed, env steps, wall time, curve, the model's folder).
    """
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback

    from tissue_env.envs import preset
    from tissue_env.training import torch_threads
    from tissue_env.training.multiagent import IndicatedParallelEnv, RestoreTruncation

    from . import zoo

    threads = torch_threads()
    task, budget = config["task"], int(config["timesteps"])
    env_id = zoo.task_id(task)
    out = Path(config["out"]) / task / f"SelfPlayPPO_s{seed}"
    ckpt = out / "checkpoints"
    shutil.rmtree(ckpt, ignore_errors=True)
    ckpt.mkdir(parents=True, exist_ok=True)
    cfg = preset(task, fidelity=zoo.TRAIN_FIDELITY, action="symmetric")
    venv = ss.pettingzoo_env_to_vec_env_v1(IndicatedParallelEnv(cfg, tumour=True, seeds=zoo.TRAIN_SEEDS))
    venv = RestoreTruncation(ss.concat_vec_envs_v1(venv, zoo.N_ENVS // 2, num_cpus=0,
                                                   base_class="stable_baselines3"))
    venv.seed(seed)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **zoo.HYPER["SelfPlayPPO"])
    every = max(1, budget // zoo.CURVE_POINTS // zoo.N_ENVS)
    c0 = time.perf_counter()
    model.learn(total_timesteps=budget, callback=CheckpointCallback(every, str(ckpt), name_prefix="m"))
    wall = time.perf_counter() - c0
    from tissue_env._files import atomic_path, write_json

    with atomic_path(out / "final.zip") as tmp:
        model.save(tmp)
    seeds = zoo.VALID_SEEDS[:zoo.CURVE_SEEDS]
    curve = []
    for p in sorted(ckpt.glob("m_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1])):
        agent = SelfPlayClinician(PPO.load(p, device="cpu"), len(cfg.tumour_shifts))
        iv = t_interval([r["return"] for r in evaluate(agent, env_id, seeds)])
        curve.append({"steps": int(p.stem.split("_")[1]), "mean": iv.mean, "lo": iv.lo, "hi": iv.hi})
    shutil.rmtree(ckpt, ignore_errors=True)
    meta = {"algo": "SelfPlayPPO", "sb3_algo": "PPO", "env": env_id, "task": task,
            "train_fidelity": zoo.TRAIN_FIDELITY,
            "multiagent": "TherapyParallelEnv(tumour=True), shared PPO policy, one-hot agent indicator, "
                          "action='symmetric'", "tumour_shifts": dict(cfg.tumour_shifts),
            "observation_space": "the task's + tumour offsets + 2 indicators", "action_space": "Box(-1, 1, (1,))",
            "seed": seed, "train_seeds": [zoo.TRAIN_SEEDS[0], zoo.TRAIN_SEEDS[-1]],
            "timesteps": int(model.num_timesteps),
            "n_envs": zoo.N_ENVS // 2, "hyper": zoo.HYPER["SelfPlayPPO"], "wall_s": wall, "commit": zoo.commit(),
            "curve_seeds": [seeds[0], seeds[-1]], "curve_split": "valid", "curve": curve,
            "torch_threads": threads,
            "curve_note": "clinician's return on the plain task (a tumour that does not adapt); steps are agent "
                          "steps (two per env step)"}
    write_json(out / "final.json", meta, indent=1)
    return {k: meta[k] for k in ("algo", "task", "seed", "timesteps", "wall_s", "curve")} | {"model": str(out)}
