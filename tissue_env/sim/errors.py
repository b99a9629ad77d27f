"""Errors raised by the simulator."""


class SimulationError(RuntimeError):
    """A step produced a non-finite value or broke a stated bound.

    Attributes name where it happened: ``step`` (index within the call),
    ``cell`` (cell index, or -1), ``bound`` (text of the bound that failed).
    The tissue is left as it was before the failing ``step`` call.
    """

    def __init__(self, message, step=-1, cell=-1, bound=""):
        super().__init__(message)
        self.step = step
        self.cell = cell
        self.bound = bound
