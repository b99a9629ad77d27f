"""Optuna search of a zoo family's hyper-parameters on validation patients (resumable).

Entry point: the code is tissue_env/studies/tune.py; ``--help`` lists the options.
"""
from tissue_env.studies.tune import main

if __name__ == "__main__":
    main()
