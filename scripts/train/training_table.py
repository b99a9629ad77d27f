"""Table of the trained models in models/ (results/training.md).

Entry point: the code is tissue_env/studies/training_table.py; ``--help`` lists the options.
"""
from tissue_env.studies.training_table import main

if __name__ == "__main__":
    main()
