"""Cold start: the first env reset and step, with an empty and with a filled numba cache.

Entry point: the code is tissue_env/studies/cold_start.py; ``--help`` lists the options.
"""
from tissue_env.studies.cold_start import main

if __name__ == "__main__":
    main()
