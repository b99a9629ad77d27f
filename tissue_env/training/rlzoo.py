"""RL Zoo (rl-zoo3) hyper-parameter files with the benchmark's settings.

    python -m tissue_env.training.rlzoo      # rewrites tissue_env/hyperparams/{ppo,sac,ppo_lstm}.yml

One entry per registered task id, from :mod:`tissue_env.training.zoo`'s
``HYPER``, ``BUDGET``, ``N_ENVS``, ``REWARD_SCALE``, ``CLIP_OBS`` and
``TRAIN_FIDELITY``: training patients (``env_kwargs: {patients: train}``),
rewards scaled by ``tissue_env.envs.wrappers.ScaleReward``, torch on one
thread (``tissue_env.training.TorchThreads``), and in ``ppo.yml`` the
observation normalisation of the benchmark's PPO-norm (VecNormalize on
observations, clip 10; RL Zoo saves it as ``vecnormalize.pkl`` and
``agents.load_sb3`` applies it).  tests/test_rlzoo.py checks the shipped files
equal what this module writes, so they cannot drift from the zoo.

    python -m rl_zoo3.train --algo ppo --env tissue_env/TherapyToxicity-v0 --gym-packages tissue_env \\
        --conf-file tissue_env/hyperparams/ppo.yml --eval-env-kwargs patients:"'valid'" -f logs
"""
from __future__ import annotations

from pathlib import Path

from tissue_env import cli
from tissue_env.training import zoo

SCRIPT = "-m tissue_env.training.rlzoo"
FOLDER = Path(__file__).resolve().parents[1] / "hyperparams"
# RL Zoo's algorithm names -> the zoo's family (the budget and settings the benchmark uses)
FILES = {"ppo": "PPO-norm", "sac": "SAC", "ppo_lstm": "RecurrentPPO"}


def _policy_kwargs(kw):
    inner = ", ".join(f"{k}={v!r}" for k, v in kw.items())
    return f"dict({inner})"


def entry(family, env_id):
    """One task id's RL Zoo entry for a zoo family (e.g. ``"PPO-norm"``)."""
    import gymnasium as gym

    import tissue_env  # noqa: F401  (registers the ids)

    env = gym.make(env_id)
    multi = isinstance(env.observation_space, gym.spaces.Dict)   # the image id: {"vector", "image"}
    env.close()
    hyper = dict(zoo.HYPER[family.removesuffix(zoo.NORM)])
    policy = ("MultiInput" if multi else "Mlp") + ("LstmPolicy" if family == "RecurrentPPO" else "Policy")
    out = {"n_envs": zoo.N_ENVS, "n_timesteps": float(zoo.BUDGET[family]), "policy": policy,
           "env_kwargs": {"patients": "train", "fidelity": zoo.TRAIN_FIDELITY},
           "env_wrapper": [{"tissue_env.envs.wrappers.ScaleReward": {"scale": zoo.REWARD_SCALE}}],
           "callback": "tissue_env.training.TorchThreads"}
    if family.endswith(zoo.NORM) and not multi:
        out["normalize"] = f"{{'norm_obs': True, 'norm_reward': False, 'clip_obs': {zoo.CLIP_OBS}}}"
    policy_kwargs = hyper.pop("policy_kwargs", None)
    out.update(hyper)
    if policy_kwargs:
        out["policy_kwargs"] = _policy_kwargs(policy_kwargs)
    return out


def hyperparams(algo):
    """The whole file of RL Zoo algorithm ``algo`` ("ppo", "sac", "ppo_lstm"): every registered id (SAC:
    every id with continuous actions)."""
    from tissue_env.envs import ENV_IDS

    return {env_id: entry(FILES[algo], env_id) for env_id in ENV_IDS
            if not (algo == "sac" and ENV_IDS[env_id] == "discrete")}


def render(algo):
    import yaml

    head = (f"# RL Zoo hyper-parameters: the tissue_env benchmark's {FILES[algo]} settings for every task id.\n"
            f"# Written by python {SCRIPT} from tissue_env/training/zoo.py; do not edit by hand.\n")
    return head + yaml.safe_dump(hyperparams(algo), sort_keys=True, default_flow_style=False)


def main(argv=None):
    ap = cli.parser(__doc__, out=str(FOLDER))
    args = cli.parse(ap, SCRIPT, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for algo in FILES:
        (out / f"{algo}.yml").write_text(render(algo))
        print(f"wrote {out / f'{algo}.yml'}")


if __name__ == "__main__":
    main()
