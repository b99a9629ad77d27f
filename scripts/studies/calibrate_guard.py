"""Calibrate the step-size guard: local stiffness estimate vs power iteration.

Entry point: the code is tissue_env/studies/calibrate_guard.py; ``--help`` lists the options.
"""
from tissue_env.studies.calibrate_guard import main

if __name__ == "__main__":
    main()
