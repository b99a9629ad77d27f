"""Why the no-growth mixture overestimates s: geometry or growth?

Entry point: the code is tissue_env/studies/mixture_vs_invasion.py; ``--help`` lists the options.
"""
from tissue_env.studies.mixture_vs_invasion import main

if __name__ == "__main__":
    main()
