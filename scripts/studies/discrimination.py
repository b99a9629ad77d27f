"""Do the therapy tasks discriminate?  The best constant dose against each
task's reference policy on common test seeds (results/discrimination.md).

Entry point: the code is tissue_env/studies/discrimination.py; ``--help`` lists the options.
"""
from tissue_env.studies.discrimination import main

if __name__ == "__main__":
    main()
