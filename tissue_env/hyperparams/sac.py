"""RL Zoo's ``--conf-file tissue_env.hyperparams.sac``: the shipped ``sac.yml`` as ``hyperparams``."""
from . import load

hyperparams = load("sac")
