"""RL Zoo's ``--conf-file tissue_env.hyperparams.ppo``: the shipped ``ppo.yml`` as ``hyperparams``."""
from . import load

hyperparams = load("ppo")
