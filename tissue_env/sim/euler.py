"""The passes of one explicit step on the kept triangulation: the forces, the Euler move under its displacement
bound, and the polarity noise.  :mod:`.dynamics` runs them once per step, :mod:`.rescue` once per substep.

``par`` is None (one thread) or the threaded passes' buffers ``(flags, abuf, pbuf, fbuf)``; each kernel here
tests it only as ``par is None`` / ``par is not None`` on its own argument, so that numba prunes the other
branch for a ``par=None`` call (:mod:`.dynamics`' module docstring says why).
"""
from ._jit import njit
from .mechanics import coefficients, edge_pass, force_pass
from .parallel import coefficients_par, displacement, edge_pass_par, force_pass_par, move_par
from .rng import normal_pair, rotate


@njit(error_model="numpy", nogil=True)
def _forces(state, geom, n, table, use_perim, par):
    """Dual edges, areas and perimeters, the energy's coefficients and the forces, written into ``geom``.

    :param state: the tissue's StateRecord (state.py).
    :param geom: its GeometryRecord; its geometry arrays are overwritten.
    :param n: the cells in use.
    :param table: the parameter table (params.COL).
    :param use_perim: whether some type has a perimeter term.
    :param par: None or the threaded passes' buffers (module docstring)."""
    tri, adj, ctype = state.tri, state.adj, state.ctype
    dvec, evec, il, area, perim, ka, gp, force = geom.dvec, geom.evec, geom.il, geom.area, geom.perim, geom.ka, \
        geom.gp, geom.force
    ntri = 2 * n
    if par is None:
        edge_pass(tri, adj, ntri, n, dvec, evec, il, area, perim)
        coefficients(n, ctype, table, area, perim, ka, gp)
        force_pass(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force)
    else:
        edge_pass_par(tri, adj, ntri, n, dvec, evec, il, area, perim, par[1], par[2])
        coefficients_par(n, ctype, table, area, perim, ka, gp)
        force_pass_par(tri, ntri, n, dvec, evec, il, ka, gp, use_perim, force, par[3])


@njit(error_model="numpy", nogil=True)
def _move(state, geom, n, table, dt, mu, use_motility, max_disp, par):
    """Euler move of every cell by ``dt (mu F + v0 n)``, in place in ``state.pos``.

    :param state: the tissue's StateRecord.
    :param geom: its GeometryRecord, with the forces current.
    :param n: the cells in use.
    :param table: the parameter table.
    :param dt: the move's time step.
    :param mu: the mobility.
    :param use_motility: whether some type is motile.
    :param max_disp: the bound on either coordinate of one cell's move (a length).
    :param par: None or the threaded passes' buffers.
    :returns: the first cell whose move breaks the bound (or is not finite), or -1.  The serial pass stops
        there (the cells before it moved); the threaded one moves every cell within the bound."""
    pos, pol, ctype, force = state.pos, state.pol, state.ctype, geom.force
    if par is not None:
        flags = par[0]
        if move_par(n, pos, force, pol, ctype, table, dt, mu, use_motility, max_disp, flags) > 0:
            for v in range(n):
                if flags[v] != 0:
                    return v
        return -1
    for v in range(n):
        dx, dy = displacement(v, force, pol, ctype, table, dt, mu, use_motility)
        if not (abs(dx) <= max_disp and abs(dy) <= max_disp):
            return v
        pos[v, 0] += dx
        pos[v, 1] += dy
    return -1


@njit(error_model="numpy", nogil=True)
def noise(n, pol, ctype, sq, key, gstep):
    """Polarity diffusion theta += sqrt(2 Dr dt) xi (xi from the counter-based
    RNG), applied to the unit vector n = (cos theta, sin theta) as a rotation.

    The threaded pass (parallel.noise_par) repeats this five-line body on purpose: one shared body, inlined
    or called, made the whole step loop 5-7 % slower (python -m studies.speed.step_ab, 5 rounds: 688 vs 650 and
    711 vs 676 us per step(50) at 100 cells), an effect on the compiled loop, not on the noise itself.

    :param n: the cells in use.
    :param pol: the (cap, 2) unit polarities, rotated in place.
    :param ctype: the cells' type indices.
    :param sq: ``sqrt(2 Dr dt)`` per type.
    :param key: the noise stream's key.
    :param gstep: the step's counter in that stream."""
    for i in range(0, n, 2):
        z1, z2 = normal_pair(key, gstep, i >> 1)
        rotate(pol, i, sq[ctype[i]] * z1)
        if i + 1 < n:
            rotate(pol, i + 1, sq[ctype[i + 1]] * z2)
