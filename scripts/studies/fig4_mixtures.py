"""Paper Fig. 4: area-perimeter distributions of 50-50 no-growth mixtures.

Entry point: the code is tissue_env/studies/fig4_mixtures.py; ``--help`` lists the options.
"""
from tissue_env.studies.fig4_mixtures import main

if __name__ == "__main__":
    main()
