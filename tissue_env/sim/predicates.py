"""Geometric predicates used by the kept triangulation.

``incircle`` is a filtered predicate: a plain floating-point determinant is
trusted when it clears Shewchuk's forward error bound; otherwise the
determinant is recomputed in double-double arithmetic (error-free
differences and products, ~106 bits).  If even that result sits inside its own
error band the four points are treated as cocircular and the answer is 0, so a
flip is never triggered by round-off and a flipped edge is never flipped back.
"""

from ._jit import njit

_EPS = 1.1102230246251565e-16  # 2**-53
_ICC_BOUND = (10.0 + 96.0 * _EPS) * _EPS
_SPLITTER = 134217729.0  # 2**27 + 1


@njit(inline="always", error_model="numpy")
def orient(ax, ay, bx, by, cx, cy):
    """Twice the signed area of triangle abc (> 0 for counter-clockwise)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(inline="always", error_model="numpy")
def _two_sum(a, b):
    s = a + b
    bb = s - a
    err = (a - (s - bb)) + (b - bb)
    return s, err


@njit(inline="always", error_model="numpy")
def _split(a):
    c = _SPLITTER * a
    hi = c - (c - a)
    return hi, a - hi


@njit(inline="always", error_model="numpy")
def _two_prod(a, b):
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, err


@njit(inline="always", error_model="numpy")
def _dd_add(ah, al, bh, bl):
    s, e = _two_sum(ah, bh)
    e += al + bl
    return _two_sum(s, e)


@njit(inline="always", error_model="numpy")
def _dd_mul(ah, al, bh, bl):
    p, e = _two_prod(ah, bh)
    e += ah * bl + al * bh
    return _two_sum(p, e)


@njit(error_model="numpy", nogil=True)
def _incircle_dd(ax, ay, bx, by, cx, cy, dx, dy, perm):
    adx, adxl = _two_sum(ax, -dx)
    ady, adyl = _two_sum(ay, -dy)
    bdx, bdxl = _two_sum(bx, -dx)
    bdy, bdyl = _two_sum(by, -dy)
    cdx, cdxl = _two_sum(cx, -dx)
    cdy, cdyl = _two_sum(cy, -dy)
    # lifts
    t1h, t1l = _dd_mul(adx, adxl, adx, adxl)
    t2h, t2l = _dd_mul(ady, adyl, ady, adyl)
    alh, all_ = _dd_add(t1h, t1l, t2h, t2l)
    t1h, t1l = _dd_mul(bdx, bdxl, bdx, bdxl)
    t2h, t2l = _dd_mul(bdy, bdyl, bdy, bdyl)
    blh, bll = _dd_add(t1h, t1l, t2h, t2l)
    t1h, t1l = _dd_mul(cdx, cdxl, cdx, cdxl)
    t2h, t2l = _dd_mul(cdy, cdyl, cdy, cdyl)
    clh, cll = _dd_add(t1h, t1l, t2h, t2l)
    # 2x2 minors
    t1h, t1l = _dd_mul(bdx, bdxl, cdy, cdyl)
    t2h, t2l = _dd_mul(cdx, cdxl, bdy, bdyl)
    m_a_h, m_a_l = _dd_add(t1h, t1l, -t2h, -t2l)
    t1h, t1l = _dd_mul(cdx, cdxl, ady, adyl)
    t2h, t2l = _dd_mul(adx, adxl, cdy, cdyl)
    m_b_h, m_b_l = _dd_add(t1h, t1l, -t2h, -t2l)
    t1h, t1l = _dd_mul(adx, adxl, bdy, bdyl)
    t2h, t2l = _dd_mul(bdx, bdxl, ady, adyl)
    m_c_h, m_c_l = _dd_add(t1h, t1l, -t2h, -t2l)
    r1h, r1l = _dd_mul(alh, all_, m_a_h, m_a_l)
    r2h, r2l = _dd_mul(blh, bll, m_b_h, m_b_l)
    r3h, r3l = _dd_mul(clh, cll, m_c_h, m_c_l)
    sh, sl = _dd_add(r1h, r1l, r2h, r2l)
    sh, sl = _dd_add(sh, sl, r3h, r3l)
    val = sh + sl
    if abs(val) <= 1e-28 * perm:
        return 0.0
    return val


@njit(error_model="numpy", nogil=True)
def incircle(ax, ay, bx, by, cx, cy, dx, dy):
    """> 0 if d lies inside the circle through counter-clockwise a, b, c;
    < 0 outside; 0 when cocircular to within double-double precision."""
    adx = ax - dx
    ady = ay - dy
    bdx = bx - dx
    bdy = by - dy
    cdx = cx - dx
    cdy = cy - dy
    bdxcdy = bdx * cdy
    cdxbdy = cdx * bdy
    alift = adx * adx + ady * ady
    cdxady = cdx * ady
    adxcdy = adx * cdy
    blift = bdx * bdx + bdy * bdy
    adxbdy = adx * bdy
    bdxady = bdx * ady
    clift = cdx * cdx + cdy * cdy
    det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady)
    perm = ((abs(bdxcdy) + abs(cdxbdy)) * alift + (abs(cdxady) + abs(adxcdy)) * blift
            + (abs(adxbdy) + abs(bdxady)) * clift)
    if det > _ICC_BOUND * perm or -det > _ICC_BOUND * perm:
        return det
    return _incircle_dd(ax, ay, bx, by, cx, cy, dx, dy, perm)
