"""Fidelity levels validated on every task's own outcomes (results/fidelity.md).

Entry point: the code is tissue_env/studies/fidelity.py; ``--help`` lists the options.
"""
from tissue_env.studies.fidelity import main

if __name__ == "__main__":
    main()
