"""Train PPO with RLlib on the therapy environments, on a local Ray or a cluster.

Entry point: the code is tissue_env/studies/train_rllib.py; ``--help`` lists the options.
"""
from tissue_env.studies.train_rllib import main

if __name__ == "__main__":
    main()
