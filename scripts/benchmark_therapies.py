"""The therapy benchmark's leaderboard (baselines and trained agents on held-out seeds).

Entry point: the code is tissue_env/studies/leaderboard.py; ``--help`` lists the options.
"""
from tissue_env.studies.leaderboard import main

if __name__ == "__main__":
    main()
