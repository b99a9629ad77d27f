"""Paper Fig. 3 and its parameter table: invasion by single-parameter mutants.

Entry point: the code is tissue_env/studies/fig3_invasion.py; ``--help`` lists the options.
"""
from tissue_env.studies.fig3_invasion import main

if __name__ == "__main__":
    main()
