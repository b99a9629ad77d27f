"""Evaluate the offline learners and the off-policy estimates (FQE, PDIS, WIS, DR) against the simulator's
truth on the test patients; writes results/offline.json and results/offline.md.

Entry point: the code is tissue_env/studies/offline_eval.py; ``--help`` lists the options.
"""
from tissue_env.studies.offline_eval import main

if __name__ == "__main__":
    main()
