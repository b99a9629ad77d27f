"""Make the offline track's Minari datasets (every task x behaviour policy, 1,000 episodes each) and
results/offline_manifest.json.

Entry point: the code is tissue_env/studies/offline_datasets.py; ``--help`` lists the options.
"""
from tissue_env.studies.offline_datasets import main

if __name__ == "__main__":
    main()
