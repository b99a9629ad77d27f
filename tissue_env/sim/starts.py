"""The :class:`~tissue_env.sim.Tissue`'s starts: random positions (hard-core, Lloyd-relaxed), given
positions, a hexagonal lattice (:class:`TissueStarts`, a base class of ``Tissue``)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from . import construct
from .params import CellType

if TYPE_CHECKING:
    from .tissue import Tissue


class TissueStarts:
    """The classmethods that build a :class:`~tissue_env.sim.Tissue` (inherited by it)."""

    @classmethod
    def random(cls, n: int, types: Sequence[CellType] | None = None, fractions: Sequence[float] | None = None,
               seed: int = 0, box: float | ArrayLike | None = None, mu: float = 1.0, min_separation: float = 0.3,
               lloyd: int = 3) -> Tissue:
        """``n`` cells at random positions in a box of side ``sqrt(n)`` (or
        ``box``); cell types drawn in exact proportions ``fractions``.

        Positions are uniform, re-drawn until no two cells are closer than
        ``min_separation`` mean spacings (default 0.3, a hard-core packing
        fraction of 0.07), then moved ``lloyd`` times to the centroids of
        their Voronoi cells (default 3).  Voronoi forces grow like 1/distance
        for nearly coincident cells and the Hessian's largest eigenvalue of a
        hard-core random start is ~50 K + ~500 gamma, so a plain uniform start
        (``min_separation=0, lloyd=0``) fails the step-size guard at
        dt = 0.01 until relaxed; three Lloyd steps bring it to ~10 K + ~40 gamma.

        :param n: the number of cells.
        :param types: the CellTypes (default: one resident).
        :param fractions: each type's share (default: equal).
        :param seed: the positions' and the noise stream's seed.
        :param box: the box's side, or (Lx, Ly) (default: ``sqrt(n)``).
        :param mu: mobility.
        :param min_separation: the least distance between two cells, in mean spacings.
        :param lloyd: Lloyd relaxation sweeps.
        :returns: the tissue.
        """
        xy, box, ct, types = construct.random_start(n, types, fractions, seed, box, min_separation, lloyd)
        t = cls(xy, box, ct, types, seed=seed, mu=mu)
        for _ in range(int(lloyd)):
            construct.lloyd_step(t)
        t._stats["rebuilds"] = 0
        t._stats["rebuild_reasons"] = []
        return t

    @classmethod
    def from_positions(cls, xy: ArrayLike, box: float | ArrayLike, cell_types: ArrayLike | None = None,
                       types: Sequence[CellType] | None = None, seed: int = 0, angles: ArrayLike | None = None,
                       mu: float = 1.0) -> Tissue:
        """Cells at given positions (wrapped into the box).

        :param xy: (n, 2) positions.
        :param box: the box's side, or (Lx, Ly).
        :param cell_types: (n,) type indices (default: all 0).
        :param types: the CellTypes (default: one resident).
        :param seed: the noise stream's seed.
        :param angles: polarity angles (default: drawn).
        :param mu: mobility.
        :returns: the tissue.
        """
        types = [CellType()] if types is None else list(types)
        try:
            arr = np.asarray(xy)
        except (ValueError, TypeError) as e:
            raise ValueError(f"positions: {e}; allowed: an (n, 2) array of real numbers") from None
        n = len(arr) if arr.ndim else 0
        if cell_types is None:
            cell_types = np.zeros(n, dtype=np.int64)
        return cls(xy, box, cell_types, types, seed=seed, angles=angles, mu=mu)

    @classmethod
    def hexagonal(cls, nx: int, ny: int, types: Sequence[CellType] | None = None, cell_types: ArrayLike | None = None,
                  seed: int = 0, area: float = 1.0, mu: float = 1.0) -> Tissue:
        """A perfect hexagonal lattice of ``nx * ny`` cells of area ``area``
        (``ny`` even) in a rectangular box ``nx d x ny d sqrt(3)/2``.

        :param nx: cells per row.
        :param ny: rows (even).
        :param types: the CellTypes (default: one resident).
        :param cell_types: type indices (default: all 0).
        :param seed: the noise stream's seed.
        :param area: each cell's area.
        :param mu: mobility.
        :returns: the tissue.
        """
        xy, box = construct.hexagonal_start(nx, ny, area)
        return cls.from_positions(xy, box, cell_types, types, seed=seed, mu=mu)
