"""Shape index q = <p / sqrt(a)> against p0 (physics check of the SPV core).

Entry point: the code is tissue_env/studies/shape_index.py; ``--help`` lists the options.
"""
from tissue_env.studies.shape_index import main

if __name__ == "__main__":
    main()
