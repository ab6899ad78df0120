"""Remote environment: free space, unilateral planar walls and solid obstacles (spheres and
axis-aligned boxes), in 1 to 3 Cartesian axes.

A wall is a half-space given by a point of its surface and its unit normal pointing into it: it
occupies normal . (x - point) > 0, and its force acts along the normal. In 1-DOF the normal is the
wall's `side` (+1: the wall occupies x > position, -1: x < position). An oblique wall (a normal not
along an axis) couples the axes: pushing into it along x gives a reaction along y too.

An obstacle is, at the slave's position, the wall tangent to it there (contact_frame): a sphere's
normal is radial, (centre - x)/|centre - x|, its depth radius - |x - centre|; a box's is the face
the slave is least deep behind. Every contact law below then sees a depth and a unit normal.

f_e is the force the slave applies to the environment; the environment pushes the slave with -f_e.
A wall only pushes: its force is clipped at zero when the damping term would pull (Kelvin-Voigt)
and vanishes out of contact.
"""

from ..core.jit import jitable
import math

from ..core.layout import (
    P_N_WALLS, P_WALL0, SHAPE_BOX, SHAPE_PLANE, SHAPE_SPHERE, W_B, W_EXP, W_K, W_MODEL, W_NORMAL, W_POINT, W_SHAPE,
    W_SIZE, WALL_STRIDE,
)


@jitable
def penetration(p, o, x, v, nd):
    """(d [m], d' [m/s]) of the plane wall whose block starts at p[o]: d = normal . (x - point), the
    depth of the state (x, v) (arrays of nd axes) inside it (d <= 0: out of contact), and its rate."""
    d = 0.0
    dd = 0.0
    for i in range(nd):
        nrm = p[o + W_NORMAL + i]
        d += nrm * (x[i] - p[o + W_POINT + i])
        dd += nrm * v[i]
    return d, dd


@jitable
def contact_frame(p, o, x, v, nd):
    """(d [m], d' [m/s], n0, n1, n2) of the wall or obstacle whose block starts at p[o] at the
    state (x, v): its depth (d <= 0: out of contact), the depth's rate n . v and the unit normal n
    into it (components of axes >= nd are 0).

    Plane: penetration, n its normal. Sphere (centre c = point, radius R = size[0]): n = (c - x)/|c - x|,
    d = R - |x - c| (at the centre itself n = +x). Box (centre c, half-extents h = size): the
    faces' depths x_i - (c_i - h_i) (n = +e_i) and (c_i + h_i) - x_i (n = -e_i); the face of the
    smallest depth (the slave is inside iff it is > 0; ties: the first axis, its low face)."""
    shape = p[o + W_SHAPE]
    if shape == SHAPE_PLANE:
        d, dd = penetration(p, o, x, v, nd)
        n1 = p[o + W_NORMAL + 1] if nd > 1 else 0.0
        n2 = p[o + W_NORMAL + 2] if nd > 2 else 0.0
        return d, dd, p[o + W_NORMAL], n1, n2
    if shape == SHAPE_SPHERE:
        r2 = 0.0
        for i in range(nd):
            r2 += (x[i] - p[o + W_POINT + i]) ** 2
        r = math.sqrt(r2)
        d = p[o + W_SIZE] - r
        if r == 0.0:
            return d, v[0], 1.0, 0.0, 0.0
        n0 = (p[o + W_POINT] - x[0]) / r
        n1 = (p[o + W_POINT + 1] - x[1]) / r if nd > 1 else 0.0
        n2 = (p[o + W_POINT + 2] - x[2]) / r if nd > 2 else 0.0
        dd = n0 * v[0]
        if nd > 1:
            dd += n1 * v[1]
        if nd > 2:
            dd += n2 * v[2]
        return d, dd, n0, n1, n2
    # box
    best = math.inf
    axis = 0
    sign = 1.0
    for i in range(nd):
        lo = x[i] - (p[o + W_POINT + i] - p[o + W_SIZE + i])
        hi = (p[o + W_POINT + i] + p[o + W_SIZE + i]) - x[i]
        if lo < best:
            best, axis, sign = lo, i, 1.0
        if hi < best:
            best, axis, sign = hi, i, -1.0
    n0 = sign if axis == 0 else 0.0
    n1 = sign if axis == 1 else 0.0
    n2 = sign if axis == 2 else 0.0
    return best, sign * v[axis], n0, n1, n2


@jitable
def _pick(i, n0, n1, n2):
    """Component i of the vector (n0, n1, n2)."""
    if i == 0:
        return n0
    return n1 if i == 1 else n2


@jitable
def wall_magnitude(d, dd, stiffness, damping, model, exponent):
    """Force [N] along the normal of one wall at depth d [m], rate dd [m/s] (0 out of contact).

    model 0: Kelvin-Voigt k d + c d'; model 1: Hunt-Crossley k d^n + c d^n d'; never negative."""
    if d <= 0.0:
        return 0.0
    if model == 1.0:
        dn = d ** exponent
        mag = stiffness * dn + damping * dn * dd
    else:
        mag = stiffness * d + damping * dd
    if mag < 0.0:
        mag = 0.0
    return mag


@jitable
def environment_force(p, x, v, nd, f):
    """The force [N] the slave at state (x, v) applies to all walls of the scenario parameters `p`:
    written into f (nd axes), the sum over walls of normal * wall_magnitude."""
    for i in range(nd):
        f[i] = 0.0
    for w in range(int(p[P_N_WALLS])):
        o = P_WALL0 + WALL_STRIDE * w
        d, dd, n0, n1, n2 = contact_frame(p, o, x, v, nd)
        mag = wall_magnitude(d, dd, p[o + W_K], p[o + W_B], p[o + W_MODEL], p[o + W_EXP])
        for i in range(nd):
            f[i] += _pick(i, n0, n1, n2) * mag


@jitable
def wall_terms(p, x, v, nd, f0, c, k, normal):
    """Walls in contact at the start of a period as a linear impedance, for an implicit step.

    Over the period the slave applies f_e = f0 + C v' + K x' to the walls (the environment pushes
    it with -f_e): f0 (nd), C and K (nd x nd, symmetric: normal normal^T per wall) are written into
    the arrays given; `normal` receives the normal of the last wall in contact. Returns True if a
    wall is in contact. Kelvin-Voigt is linear already (f_e = n (k n.(x - point) + c n.v)).
    Hunt-Crossley is linearised at the depth d0: k d^n ~ k d0^n + k n d0^(n-1) (d - d0),
    c d^n d' ~ c d0^n d'. Integrating the wall implicitly keeps stiff contact passive at 1 kHz; an
    explicit wall force on 10 g would inject energy above about 4 m/dt^2 = 40 kN/m.
    """
    for i in range(nd):
        f0[i] = 0.0
        normal[i] = 0.0
        for j in range(nd):
            c[i, j] = 0.0
            k[i, j] = 0.0
    contact = False
    for w in range(int(p[P_N_WALLS])):
        o = P_WALL0 + WALL_STRIDE * w
        d, _, n0, n1, n2 = contact_frame(p, o, x, v, nd)
        if d <= 0.0:
            continue
        kw = p[o + W_K]
        bw = p[o + W_B]
        if p[o + W_MODEL] == 1.0:
            n = p[o + W_EXP]
            dn = d ** n
            k_lin = kw * n * d ** (n - 1.0)
            c_w = bw * dn
            # the force's offset at the start state x: k d0^n along the normal, minus K x
            nx = 0.0
            for i in range(nd):
                nx += _pick(i, n0, n1, n2) * x[i]
            for i in range(nd):
                nrm = _pick(i, n0, n1, n2)
                f0[i] += nrm * kw * dn - k_lin * nrm * nx
        else:
            k_lin = kw
            c_w = bw
            # n . point of the plane: the wall's own point, or the obstacle's tangent plane at x
            # (n . x - d: the plane through the point of the surface below x)
            np_ = 0.0
            if p[o + W_SHAPE] == SHAPE_PLANE:
                for i in range(nd):
                    np_ += p[o + W_NORMAL + i] * p[o + W_POINT + i]
            elif p[o + W_SHAPE] == SHAPE_BOX:  # the face's plane: +-(c_i -+ h_i) along its axis
                for i in range(nd):
                    nrm = _pick(i, n0, n1, n2)
                    if nrm > 0.0:
                        np_ = p[o + W_POINT + i] - p[o + W_SIZE + i]
                    elif nrm < 0.0:
                        np_ = -(p[o + W_POINT + i] + p[o + W_SIZE + i])
            else:
                for i in range(nd):
                    np_ += _pick(i, n0, n1, n2) * x[i]
                np_ -= d
            for i in range(nd):
                f0[i] += -kw * _pick(i, n0, n1, n2) * np_
        for i in range(nd):
            for j in range(nd):
                nn = _pick(i, n0, n1, n2) * _pick(j, n0, n1, n2)
                c[i, j] += c_w * nn
                k[i, j] += k_lin * nn
            normal[i] = _pick(i, n0, n1, n2)
        contact = True
    return contact


@jitable
def wall_force(x, v, position, side, stiffness, damping, model, exponent):
    """Force [N] a 1-DOF slave at (x, v) applies to one wall at `position` occupying side * (x -
    position) > 0 (side = +1 or -1): side * wall_magnitude."""
    return side * wall_magnitude(side * (x - position), side * v, stiffness, damping, model, exponent)
