"""Train the benchmark's RL agents on every therapy task (resumable).

Entry point: the code is tissue_env/studies/zoo.py; ``--help`` lists the options.
"""
from tissue_env.studies.zoo import main

if __name__ == "__main__":
    main()
