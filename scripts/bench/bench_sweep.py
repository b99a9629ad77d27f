"""Speed-up of the sweep runner from 1 to 2 workers, local and Ray. Not a test.

Entry point: the code is tissue_env/studies/bench_sweep.py; ``--help`` lists the options.
"""
from tissue_env.studies.bench_sweep import main

if __name__ == "__main__":
    main()
