"""Multi-agent training on TherapyParallelEnv with SuperSuit and SB3: one
shared PPO policy plays every agent (parameter sharing with an agent
indicator), i.e. independent learners that share weights; with --tumour the
same network also plays the adaptive tumour, which is self-play in a
zero-sum game against the clinicians.

    python -m tissue_env.training.multiagent [--timesteps 50000] [--tumour] [--n-envs 2] [--horizon 200]
        [--out models/multiagent] [--eval-episodes 5] [--no-progress]

Truncation: SuperSuit's SB3 wrapper folds ``truncated`` into ``done`` and
does not mark it, so SB3 would treat the horizon as a real end and not
bootstrap the value there.  :class:`RestoreTruncation` puts SB3's marker
back: the last step's info of every episode carries ``end`` (the reason it
ended; SuperSuit merges the reset's info into it, which would clobber
``reason``), and a done whose end is "horizon" or "error" gets ``info["TimeLimit.truncated"] = True``
(SuperSuit already stores ``terminal_observation``), which is what SB3's
on-policy and off-policy algorithms read to bootstrap.

Writes ``<out>/final.zip`` and ``final.json`` (timesteps, wall time, and the
evaluation: clinicians' mean return with the trained policy and with no
dose, against the trained tumour if there is one).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from tissue_env import cli
from tissue_env.envs.parallel_env import TherapyParallelEnv

SCRIPT = "-m tissue_env.training.multiagent"


class RestoreTruncation(VecEnvWrapper):
    """Mark the truncations SuperSuit's SB3 wrapper folds into ``done`` (see the module note), and take
    SB3's ``seed()`` that SuperSuit's ``ConcatVecEnv`` lacks (SuperSuit's bug: ``PPO(..., seed=0)`` on
    ``concat_vec_envs_v1`` raised ``AttributeError``): the seed goes to the next reset.

    :param venv: the vector env ``supersuit.concat_vec_envs_v1(..., base_class="stable_baselines3")`` gives.
    """

    TRUNCATED = ("horizon", "error")

    def __init__(self, venv):
        super().__init__(venv)
        self._seed = None

    def seed(self, seed=None):
        """Keep ``seed`` for the next reset.

        :param seed: the seed SB3 passes (or None).
        :returns: ``[seed]``.
        """
        # SuperSuit's SB3 wrapper forwards seed() to a ConcatVecEnv that has none (SB3 >= 2.x calls it):
        # keep the seed and pass it to the next reset, which ConcatVecEnv does take
        self._seed = seed
        return [seed]

    def reset(self):
        obs, infos = self.venv.venv.reset(seed=self._seed)
        self.venv.reset_infos = infos
        self._seed = None
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for i, d in enumerate(dones):
            if d:
                infos[i]["TimeLimit.truncated"] = infos[i].get("end") in self.TRUNCATED
        return obs, rewards, dones, infos


class IndicatedParallelEnv(TherapyParallelEnv):
    """TherapyParallelEnv for one shared policy (parameter sharing): a
    one-hot agent indicator (0 / 1) appended to every agent's observation.
    SuperSuit's ``agent_indicator_v0`` scales its indicator to the space's
    largest bound (1e6 for these observations), which swamps an unnormalised
    network's input.

    :param config: the env's ``TherapyConfig`` (``action="symmetric"`` where the tumour plays: SuperSuit pads
        every agent's box to [-1, 1]).
    :param tumour: whether the adaptive tumour is an agent.
    :param seeds: None, or the patients every episode's is drawn from (a generator seeded by the first
        ``reset(seed=...)``), e.g. ``TRAIN_SEEDS``.
    """

    def __init__(self, config, tumour=False, seeds=None):
        super().__init__(config, tumour=tumour)
        k = len(self.possible_agents)
        lo, hi = self._obs_space.low, self._obs_space.high
        self._obs_space = spaces.Box(np.concatenate([lo, np.zeros(k, np.float32)]),
                                     np.concatenate([hi, np.ones(k, np.float32)]), dtype=np.float32)
        self._seeds = None if seeds is None else np.asarray(seeds)
        self._seed_rng = np.random.default_rng(0)

    def _observe(self):
        out = super()._observe()
        eye = np.eye(len(self.possible_agents), dtype=np.float32)
        return {a: np.concatenate([v, eye[self.possible_agents.index(a)]]) for a, v in out.items()}

    def reset(self, seed=None, options=None):
        """PettingZoo's reset; with ``seeds``, the patient is drawn from them.

        :param seed: None, or the seed of the patient draw (without ``seeds``: the patient's own seed).
        :param options: passed on.
        :returns: ``(observations, infos)``, per agent.
        """
        if self._seeds is None:
            return super().reset(seed=seed, options=options)
        if seed is not None:
            self._seed_rng = np.random.default_rng(seed)
        return super().reset(seed=int(self._seed_rng.choice(self._seeds)), options=options)


def sb3_vec_env(parallel_env, n_envs=1):
    """A PettingZoo parallel env as an SB3 vector env through SuperSuit, with the package's workarounds:
    ``pettingzoo_env_to_vec_env_v1`` (one vector entry per agent), ``concat_vec_envs_v1(n_envs,
    base_class="stable_baselines3")`` in this process, then :class:`RestoreTruncation` (truncations marked for
    SB3's bootstrap; ``seed()`` that SuperSuit's vector env lacks).  Needs the ``rl`` extra (SuperSuit).

    :param parallel_env: a :class:`~tissue_env.envs.TherapyParallelEnv` (e.g. :class:`IndicatedParallelEnv` for
        one shared policy).
    :param n_envs: copies of the env side by side (an integer >= 1).
    :returns: the SB3 ``VecEnv`` (``n_envs`` x agents entries).
    :raises ValueError: ``n_envs`` below 1.
    """
    import supersuit as ss

    from tissue_env._checks import integer

    n_envs = integer("n_envs", n_envs, 1)
    venv = ss.pettingzoo_env_to_vec_env_v1(parallel_env)
    venv = ss.concat_vec_envs_v1(venv, n_envs, num_cpus=0, base_class="stable_baselines3")
    return RestoreTruncation(venv)


def make_env(args, seed=None):
    """The script's env: the default task with symmetric actions, one shared policy's indicator.

    :param args: the parsed command line (``horizon``, ``tumour``).
    :param seed: unused (kept for callers that pass one).
    :returns: an :class:`IndicatedParallelEnv`.
    """
    from tissue_env.envs import preset

    cfg = preset("default", action="symmetric", horizon=args.horizon)
    return IndicatedParallelEnv(cfg, tumour=args.tumour)


def evaluate(model, args, episodes, zero_clinicians=False):
    """The clinicians' mean return of ``model`` playing every agent.

    :param model: the trained shared policy (SB3's ``predict``).
    :param args: the parsed command line (as :func:`make_env`).
    :param episodes: episodes, seeds 9000, 9001, ...
    :param zero_clinicians: the clinicians dose 0 (the tumour still plays ``model``).
    :returns: ``(mean, std)`` of the clinicians' returns.
    """
    env = make_env(args)
    rets = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=9000 + ep)
        total = 0.0
        while env.agents:
            acts = {}
            for a, o in obs.items():
                act, _ = model.predict(o, deterministic=True)
                if zero_clinicians and a.startswith("clinician"):
                    act = np.array([-1.0], np.float32)  # dose 0
                acts[a] = act
            obs, rew, term, trunc, info = env.step(acts)
            total += rew[next(a for a in rew if a.startswith("clinician"))]
        rets.append(total)
    return float(np.mean(rets)), float(np.std(rets))


def main(argv=None):
    """Train the shared policy (``--help``) and write ``final.zip`` and ``final.json``.

    :param argv: the command line (default: ``sys.argv[1:]``).
    :returns: the metadata written to ``final.json``.
    """
    ap = cli.parser(__doc__, out="models/multiagent")
    ap.add_argument("--timesteps", type=int, default=50_000)
    ap.add_argument("--tumour", action="store_true")
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=200)
    ap.add_argument("--eval-episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--torch-threads", type=int, default=None,
                    help="torch intra-op threads (default: $TISSUE_TORCH_THREADS or 1: the envs keep the cores)")
    args = cli.parse(ap, SCRIPT, argv)
    from stable_baselines3 import PPO

    from tissue_env.training import torch_threads

    threads = torch_threads(args.torch_threads)

    venv = sb3_vec_env(make_env(args), args.n_envs)
    model = PPO("MlpPolicy", venv, seed=args.seed, device="cpu", verbose=0, n_steps=256, batch_size=256)
    c0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, progress_bar=not args.no_progress)
    wall = time.perf_counter() - c0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "final.zip")
    trained = evaluate(model, args, args.eval_episodes)
    no_dose = evaluate(model, args, args.eval_episodes, zero_clinicians=True)
    meta = {"algo": "PPO", "env": "TherapyParallelEnv", "tumour": args.tumour, "timesteps": int(model.num_timesteps),
            "wall_s": wall, "torch_threads": threads, "clinician_return_trained": trained,
            "clinician_return_no_dose": no_dose,
            "command": args.command}
    (out / "final.json").write_text(json.dumps(meta, indent=1))
    print(json.dumps(meta, indent=1))
    return meta


if __name__ == "__main__":
    main()
