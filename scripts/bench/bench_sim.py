"""Speed of the SPV core: cell-steps per second, split by phase, threads, compile time and memory.

Entry point: the code is tissue_env/studies/bench_sim.py; ``--help`` lists the options.
"""
from tissue_env.studies.bench_sim import main

if __name__ == "__main__":
    main()
