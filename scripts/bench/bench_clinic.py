"""What the clinic (PK, toxicity, biopsies) and the redesign cost per env step.

Entry point: the code is tissue_env/studies/bench_clinic.py; ``--help`` lists the options.
"""
from tissue_env.studies.bench_clinic import main

if __name__ == "__main__":
    main()
