"""Train the offline learners (BC, CQL, IQL, TD3+BC) on every offline dataset; models go to
models/offline/<task>/<learner>-<behaviour>/.

Entry point: the code is tissue_env/studies/offline_train.py; ``--help`` lists the options.
"""
from tissue_env.studies.offline_train import main

if __name__ == "__main__":
    main()
