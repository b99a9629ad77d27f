"""End-to-end training throughput: env steps per second inside SB3's
``learn()`` for PPO and SAC with the benchmark's settings, against the same
vector env's own rate, in the same run.

    python -m studies.speed.train_throughput [--ids tissue_env/TherapyToxicity-v0] [--n-envs 2,8]
        [--rounds 3] [--steps 4096] [--fidelity faster]

Per id and ``n_envs``: the native vector env of the documented training
entry (``tissue_env.envs.sb3.make_sb3_vec_env``, ``patients="train"``, the
given fidelity; episodes end and reset as in training); blocks, interleaved
round by round (order reversed every other round): "env" steps it with
uniform random actions (the vector env's own rate: SB3's ``VecEnv.step``,
no learner); "PPO 1 thread" / "PPO N threads" run ``PPO.learn(--steps)``
with the zoo's PPO settings (tissue_env.training.zoo.HYPER: n_steps 256,
batch 128, 10 epochs, 64x64 MLP) after ``tissue_env.training.torch_threads(k)``;
"SAC ..." likewise with the zoo's SAC settings (one gradient step per vector
step), timed after its ``learning_starts`` random steps (the steady rate a
long run sees).  Rates are medians (min-max) over rounds; "of env" is the
median of the per-round ratios to the env block.  N threads is torch's own
default on this machine (one per core: what a script that does not set it
gets).  Nothing else should run meanwhile: the report gives the load
average before the start.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli

SCRIPT = "-m studies.speed.train_throughput"


def _venv(env_id, n_envs, fidelity, seed):
    from tissue_env.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs={"fidelity": fidelity, "patients": "train"})
    venv.reset()
    return venv


def env_rate(venv, steps, seed):
    rng = np.random.default_rng(seed)
    space = venv.action_space
    n = venv.num_envs
    actions = rng.uniform(space.low, space.high, (steps // n + 1, n) + space.shape).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions[: steps // n]:
        venv.step(a)
    return (steps // n) * n / (time.perf_counter() - t0)


def learn_rate(algo, venv, steps, threads, seed):
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from tissue_env.training import torch_threads
    from tissue_env.training.zoo import HYPER

    got = torch_threads(threads)
    Algo = {"PPO": PPO, "SAC": SAC}[algo]
    model = Algo("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **HYPER[algo])
    warm = int(HYPER[algo].get("learning_starts", 0))

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__(0)
            self.t0 = self.n0 = None

        def _on_step(self):
            if self.t0 is None and self.model.num_timesteps >= warm:
                self.t0, self.n0 = time.perf_counter(), self.model.num_timesteps
            return True

    clock = Clock()
    t_start = time.perf_counter()
    model.learn(total_timesteps=warm + steps, callback=clock)
    t_end = time.perf_counter()
    if clock.t0 is None:
        clock.t0, clock.n0 = t_start, 0
    return (model.num_timesteps - clock.n0) / (t_end - clock.t0), got


def main(argv=None):
    ap = cli.parser(__doc__)
    ap.add_argument("--ids", default="tissue_env/TherapyToxicity-v0")
    ap.add_argument("--n-envs", default="2,8")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--fidelity", default="faster")
    ap.add_argument("--algos", default="PPO,SAC")
    args = cli.parse(ap, SCRIPT, argv)
    import torch

    import tissue_env  # noqa: F401

    many = max(2, torch.get_num_threads())   # torch's own default here (nothing has set it yet): one per core
    load = os.getloadavg()[0]
    blocks = [("env", None)] + [(a, k) for a in args.algos.split(",") for k in (1, many)]
    rows, js = [], {"command": args.command, "load_before": load, "steps": args.steps, "results": {}}
    for env_id in args.ids.split(","):
        for n_envs in (int(x) for x in args.n_envs.split(",")):
            rates = {b: [] for b in blocks}
            threads = {}
            for r in report.progress(range(args.rounds), f"{env_id.split('/')[-1]} x{n_envs}", unit="round"):
                order = blocks if r % 2 == 0 else blocks[::-1]
                for b in order:
                    venv = _venv(env_id, n_envs, args.fidelity, seed=r)
                    try:
                        if b[0] == "env":
                            rates[b].append(env_rate(venv, args.steps, r))
                        else:
                            rate, threads[b] = learn_rate(b[0], venv, args.steps, b[1], r)
                            rates[b].append(rate)
                    finally:
                        venv.close()
            env = np.asarray(rates[("env", None)])
            res = {}
            for b in blocks:
                x = np.asarray(rates[b])
                name = "env (random actions)" if b[0] == "env" else f"{b[0]} {threads[b]} thread(s)"
                ratio = float(np.median(x / env))
                res[name] = {"median": float(np.median(x)), "min": float(x.min()), "max": float(x.max()),
                             "of_env": ratio, "rounds": x.tolist()}
                rows.append((env_id.split("/")[-1], n_envs, name, f"{np.median(x):.0f} ({x.min():.0f}-{x.max():.0f})",
                             "-" if b[0] == "env" else f"{100 * ratio:.0f} %"))
            js["results"][f"{env_id}|{n_envs}"] = res
    out = Path(args.out)
    (out / "train_throughput.json").write_text(json.dumps(js, indent=1))
    lines = report.header("Training throughput: env steps/s inside learn() against the vector env's own rate",
                          args.command, f"Load average before the start: {load:.2f}.",
                          f"Fidelity {args.fidelity!r}, training patients, native vector env",
                          "(make_sb3_vec_env), the zoo's PPO and SAC settings; medians (min-max) over",
                          f"{args.rounds} interleaved rounds of {args.steps} env steps (SAC: after its",
                          "learning_starts); 'of env' = median per-round ratio to the env block.")
    lines += report.table(["id", "n_envs", "block", "env steps/s", "of env"], rows)
    report.write(out / "train_throughput.md", lines, echo=True)
    return js


if __name__ == "__main__":
    main()
