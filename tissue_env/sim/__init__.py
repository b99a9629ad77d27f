"""SPV simulator: numpy + numba, no RL, plotting or file formats beyond save/load."""


from . import _jit  # noqa: E402,F401  (chooses the numba cache directory: see _jit.py)
from .errors import SimulationError  # noqa: E402
from .growth import Growth  # noqa: E402
from .params import FIELDS, CellType  # noqa: E402
from .tissue import MIN_CELLS, GuardWarning, RateWarning, Tissue, WorkBudgetError  # noqa: E402

__all__ = ["CellType", "Tissue", "Growth", "SimulationError", "FIELDS", "MIN_CELLS", "RateWarning", "GuardWarning",
           "WorkBudgetError"]
