"""Training throughput: env steps/s inside SB3's learn() (PPO, SAC) against the same vector env's own rate.

Entry point: the code is tissue_env/studies/train_throughput.py; ``--help`` lists the options.
"""
from tissue_env.studies.train_throughput import main

if __name__ == "__main__":
    main()
