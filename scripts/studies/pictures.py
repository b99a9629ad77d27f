"""Pictures for the README and the docs site: the invasion animation and one picture per task card.

Entry point: the code is tissue_env/studies/pictures.py; ``--help`` lists the options.
"""
from tissue_env.studies.pictures import main

if __name__ == "__main__":
    main()
