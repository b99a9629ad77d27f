"""Work-precision: error against run time for every accuracy knob.

Entry point: the code is tissue_env/studies/work_precision.py; ``--help`` lists the options.
"""
from tissue_env.studies.work_precision import main

if __name__ == "__main__":
    main()
