"""Stability study: stiff and extreme cases, what holds and what is refused.

Entry point: the code is tissue_env/studies/stability.py; ``--help`` lists the options.
"""
from tissue_env.studies.stability import main

if __name__ == "__main__":
    main()
