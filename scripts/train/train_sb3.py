"""Train a Stable-Baselines3 agent on a registered therapy environment.

Entry point: the code is tissue_env/studies/train_sb3.py; ``--help`` lists the options.
"""
from tissue_env.studies.train_sb3 import main

if __name__ == "__main__":
    main()
