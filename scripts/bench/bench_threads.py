"""One thread against two, interleaved in one process on the same tissue.

Entry point: the code is tissue_env/studies/bench_threads.py; ``--help`` lists the options.
"""
from tissue_env.studies.bench_threads import main

if __name__ == "__main__":
    main()
