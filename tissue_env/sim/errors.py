"""Errors raised by the simulator."""


class SimulationError(RuntimeError):
    """A step produced a non-finite value or broke a stated bound.

    Attributes name where it happened: ``step`` (index within the call),
    ``cell`` (cell index, or -1), ``bound`` (text of the bound that failed).
    ``kind``: "blowup" (non-finite or too-large move), "rebuild" (the
    triangulation could not be repaired), "too_many" / "too_few" (the cell
    number left its allowed range), "events" (rate * dt far from small),
    "budget" (``step(..., substep=True)`` needed more than ``max_substeps``
    substeps per step: the geometry stiffened within the call), "flips" (a step's Delaunay repairs passed
    the flip budget, ``Tissue.flip_budget``).
    The tissue is left as it was before the failing ``step`` call (for
    "too_many" / "too_few" / "events": as it was after the last good step).

    :param message: what failed.
    :param step: the step index within the call (-1: unknown).
    :param cell: the cell index (-1: none).
    :param bound: the text of the bound that failed.
    :param kind: the failure's kind (see above).
    """

    def __init__(self, message, step=-1, cell=-1, bound="", kind="other"):
        super().__init__(message)
        self.kind = kind
        self.step = step
        self.cell = cell
        self.bound = bound
