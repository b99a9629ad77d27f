"""RL Zoo (rl-zoo3) hyper-parameter files with the benchmark's settings.

    python -m tissue_env.training.rlzoo      # rewrites tissue_env/hyperparams/{ppo,sac,ppo_lstm}.yml

One entry per registered task id, from :mod:`tissue_env.training.zoo`'s
``HYPER``, ``BUDGET``, ``N_ENVS``, ``REWARD_SCALE``, ``CLIP_OBS`` and
``TRAIN_FIDELITY``: training patients (``env_kwargs: {patients: train}``),
rewards scaled for training only (the callback
``tissue_env.training.ScaleTrainingReward``: RL Zoo's ``enjoy`` and its
evaluation envs see the task's own rewards), torch on one thread
(``tissue_env.training.TorchThreads``), and in ``ppo.yml`` the
observation normalisation of the benchmark's PPO-norm (VecNormalize on
observations, clip 10; RL Zoo saves it as ``vecnormalize.pkl`` and
``agents.load_sb3`` applies it).  tests/test_rlzoo.py checks the shipped files
equal what this module writes, so they cannot drift from the zoo.

The files ship with the package; RL Zoo reads them from any folder through
its python-package form of ``--conf-file`` (``tissue_env.hyperparams.ppo``
is a module whose ``hyperparams`` is the file's content):

    python -m rl_zoo3.train --algo ppo --env tissue_env/TherapyToxicity-v0 --gym-packages tissue_env \\
        --conf-file tissue_env.hyperparams.ppo --eval-env-kwargs patients:"'valid'" -f logs
    python -m rl_zoo3.enjoy --algo ppo --env tissue_env/TherapyToxicity-v0 --gym-packages tissue_env -f logs \\
        --no-render -n 2000      # prints the task's (unscaled) episode returns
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
    """One task id's RL Zoo entry for a zoo family.

    :param family: a zoo family, e.g. ``"PPO-norm"``.
    :param env_id: a registered task id.
    :returns: the entry as RL Zoo's yml holds it (a dict).
    """
    import gymnasium as gym

    import tissue_env  # noqa: F401  (registers the ids)

    env = gym.make(env_id)
    multi = isinstance(env.observation_space, gym.spaces.Dict)   # the image id: {"vector", "image"}
    env.close()
    hyper = dict(zoo.HYPER[family.removesuffix(zoo.NORM)])
    policy = ("MultiInput" if multi else "Mlp") + ("LstmPolicy" if family == "RecurrentPPO" else "Policy")
    out = {"n_envs": zoo.N_ENVS, "n_timesteps": float(zoo.BUDGET[family]), "policy": policy,
           "env_kwargs": {"patients": "train", "fidelity": zoo.TRAIN_FIDELITY},
           "callback": ["tissue_env.training.TorchThreads",
                        {"tissue_env.training.ScaleTrainingReward": {"scale": zoo.REWARD_SCALE}}]}
    if family.endswith(zoo.NORM) and not multi:
        out["normalize"] = f"{{'norm_obs': True, 'norm_reward': False, 'clip_obs': {zoo.CLIP_OBS}}}"
    policy_kwargs = hyper.pop("policy_kwargs", None)
    out.update(hyper)
    if policy_kwargs:
        out["policy_kwargs"] = _policy_kwargs(policy_kwargs)
    return out


def hyperparams(algo):
    """The whole file of an RL Zoo algorithm: every registered id (SAC: every id with continuous actions).

    :param algo: RL Zoo's name, one of ``"ppo"``, ``"sac"``, ``"ppo_lstm"``.
    :returns: ``{env_id: entry}``.
    """
    from tissue_env.envs import ENV_IDS

    return {env_id: entry(FILES[algo], env_id) for env_id in ENV_IDS
            if not (algo == "sac" and ENV_IDS[env_id] == "discrete")}


def render(algo):
    """The yml text of :func:`hyperparams` with its header.

    :param algo: RL Zoo's name, one of ``"ppo"``, ``"sac"``, ``"ppo_lstm"``.
    :returns: the file's text.
    """
    import yaml

    head = (f"# RL Zoo hyper-parameters: the tissue_env benchmark's {FILES[algo]} settings for every task id.\n"
            f"# Written by python {SCRIPT} from tissue_env/training/zoo.py; do not edit by hand.\n")
    return head + yaml.safe_dump(hyperparams(algo), sort_keys=True, default_flow_style=False)


def main(argv=None):
    """Write the RL Zoo hyper-parameter files (``--help``).

    :param argv: the command line (default: ``sys.argv[1:]``).
    """
    ap = cli.parser(__doc__, out=str(FOLDER))
    args = cli.parse(ap, SCRIPT, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for algo in FILES:
        tmp = out / f".{algo}.yml.tmp"
        tmp.write_text(render(algo))
        tmp.replace(out / f"{algo}.yml")
        print(f"wrote {out / f'{algo}.yml'}")


if __name__ == "__main__":
    main()
