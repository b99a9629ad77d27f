"""Shape index and energy per cell against the cellGPU reference values.

Entry point: the code is tissue_env/studies/compare_cellgpu.py; ``--help`` lists the options.
"""
from tissue_env.studies.compare_cellgpu import main

if __name__ == "__main__":
    main()
