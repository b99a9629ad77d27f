"""RL Zoo's hyper-parameter files of the benchmark, shipped with the package.

``ppo.yml``, ``sac.yml`` and ``ppo_lstm.yml`` (written by
``python -m tissue_env.training.rlzoo``) sit in this folder; the modules
``tissue_env.hyperparams.ppo``, ``.sac`` and ``.ppo_lstm`` expose each as
``hyperparams``, the form RL Zoo's ``--conf-file`` takes for a python
package, so that ``--conf-file tissue_env.hyperparams.ppo`` works from any
folder of an installed package.
"""
from __future__ import annotations

from importlib import resources

from tissue_env._checks import invalid

ALGOS = ("ppo", "sac", "ppo_lstm")


def path(algo: str):
    """The shipped yml file of an RL Zoo algorithm.

    :param algo: one of :data:`ALGOS`.
    :returns: a path-like to the file inside the installed package.
    :raises ValueError: for another name.
    """
    if algo not in ALGOS:
        raise invalid("algo", algo, f"{list(ALGOS)}")
    return resources.files(__name__) / f"{algo}.yml"


def load(algo: str) -> dict:
    """The hyper-parameters of an RL Zoo algorithm, read with ``yaml.safe_load``.

    :param algo: one of :data:`ALGOS`.
    :returns: ``{env_id: entry}`` as RL Zoo's yml holds it.
    """
    import yaml

    return yaml.safe_load(path(algo).read_text())
