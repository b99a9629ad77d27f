"""Paper Fig. 2: growth of a homogeneous tissue under three couplings.

Entry point: the code is tissue_env/studies/fig2_growth.py; ``--help`` lists the options.
"""
from tissue_env.studies.fig2_growth import main

if __name__ == "__main__":
    main()
