"""Flip cycling: Delaunay flips per step against the real neighbour changes, in liquid and active tissues.

Entry point: the code is tissue_env/studies/flip_cycling.py; ``--help`` lists the options.
"""
from tissue_env.studies.flip_cycling import main

if __name__ == "__main__":
    main()
