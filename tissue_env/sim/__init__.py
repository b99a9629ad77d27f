"""SPV simulator: numpy + numba, no RL, plotting or file formats beyond save/load."""
from .errors import SimulationError
from .params import FIELDS, CellType
from .tissue import MIN_CELLS, Tissue

__all__ = ["CellType", "Tissue", "SimulationError", "FIELDS", "MIN_CELLS"]
