"""Step-loop speed of this checkout against a git revision, interleaved.

Entry point: the code is tissue_env/studies/step_ab.py; ``--help`` lists the options.
"""
from tissue_env.studies.step_ab import main

if __name__ == "__main__":
    main()
