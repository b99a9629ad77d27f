"""Paper Fig. 5 and the p0 sign question: full invasions against the no-growth-mixture and mean-field
predictions.

Entry point: the code is tissue_env/studies/fig5_predictors.py; ``--help`` lists the options.
"""
from tissue_env.studies.fig5_predictors import main

if __name__ == "__main__":
    main()
