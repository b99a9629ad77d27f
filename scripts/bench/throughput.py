"""Training throughput per fidelity: env steps/s, lanes, reset cost, overhead outside the kernels.

Entry point: the code is tissue_env/studies/throughput.py; ``--help`` lists the options.
"""
from tissue_env.studies.throughput import main

if __name__ == "__main__":
    main()
