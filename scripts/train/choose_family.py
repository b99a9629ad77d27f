"""Choose, per therapy task, the agent family that gets the long training budget, on validation patients.

Entry point: the code is tissue_env/studies/choose_family.py; ``--help`` lists the options.
"""
from tissue_env.studies.choose_family import main

if __name__ == "__main__":
    main()
