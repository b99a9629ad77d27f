"""Write RL Zoo hyper-parameter files (tissue_env/hyperparams/*.yml) with the benchmark's settings.

Entry point: the code is tissue_env/studies/rlzoo.py; ``--help`` lists the options.
"""
from tissue_env.studies.rlzoo import main

if __name__ == "__main__":
    main()
