"""RL Zoo's ``--conf-file tissue_env.hyperparams.ppo_lstm``: the shipped ``ppo_lstm.yml`` as ``hyperparams``."""
from . import load

hyperparams = load("ppo_lstm")
