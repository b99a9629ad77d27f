"""Speed of the therapy environment: env steps per second, reset time, where a vector step's time goes.

Entry point: the code is tissue_env/studies/bench_env.py; ``--help`` lists the options.
"""
from tissue_env.studies.bench_env import main

if __name__ == "__main__":
    main()
