"""What the biopsy task's agents give each hidden phenotype (results/hidden_policy.md).

Entry point: the code is tissue_env/studies/hidden_policy.py; ``--help`` lists the options.
"""
from tissue_env.studies.hidden_policy import main

if __name__ == "__main__":
    main()
