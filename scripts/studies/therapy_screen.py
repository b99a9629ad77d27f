"""Therapy screen: predicted against measured selection coefficients.

Entry point: the code is tissue_env/studies/therapy_screen.py; ``--help`` lists the options.
"""
from tissue_env.studies.therapy_screen import main

if __name__ == "__main__":
    main()
