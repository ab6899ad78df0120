"""Remote environment: free space or unilateral planar walls, in 1 to 3 Cartesian axes.

A wall is a half-space given by a point of its surface and its unit normal pointing into it: it
occupies normal . (x - point) > 0, and its force acts along the normal. In 1-DOF the normal is the
wall's `side` (+1: the wall occupies x > position, -1: x < position). An oblique wall (a normal not
along an axis) couples the axes: pushing into it along x gives a reaction along y too.

f_e is the force the slave applies to the environment; the environment pushes the slave with -f_e.
A wall only pushes: its force is clipped at zero when the damping term would pull (Kelvin-Voigt)
and vanishes out of contact.
"""

from ..core.jit import jitable
from ..core.layout import P_N_WALLS, P_WALL0, W_B, W_EXP, W_K, W_MODEL, W_NORMAL, W_POINT, WALL_STRIDE


@jitable
def penetration(p, o, x, v, nd):
    """(d [m], d' [m/s]) of the wall whose block starts at p[o]: d = normal . (x - point), the depth
    of the state (x, v) (arrays of nd axes) inside it (d <= 0: out of contact), and its rate."""
    d = 0.0
    dd = 0.0
    for i in range(nd):
        nrm = p[o + W_NORMAL + i]
        d += nrm * (x[i] - p[o + W_POINT + i])
        dd += nrm * v[i]
    return d, dd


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
        d, dd = penetration(p, o, x, v, nd)
        mag = wall_magnitude(d, dd, p[o + W_K], p[o + W_B], p[o + W_MODEL], p[o + W_EXP])
        for i in range(nd):
            f[i] += p[o + W_NORMAL + i] * mag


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
        d, _ = penetration(p, o, x, v, nd)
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
                nx += p[o + W_NORMAL + i] * x[i]
            for i in range(nd):
                nrm = p[o + W_NORMAL + i]
                f0[i] += nrm * kw * dn - k_lin * nrm * nx
        else:
            k_lin = kw
            c_w = bw
            np_ = 0.0
            for i in range(nd):
                np_ += p[o + W_NORMAL + i] * p[o + W_POINT + i]
            for i in range(nd):
                f0[i] += -kw * p[o + W_NORMAL + i] * np_
        for i in range(nd):
            for j in range(nd):
                nn = p[o + W_NORMAL + i] * p[o + W_NORMAL + j]
                c[i, j] += c_w * nn
                k[i, j] += k_lin * nn
            normal[i] = p[o + W_NORMAL + i]
        contact = True
    return contact


@jitable
def wall_force(x, v, position, side, stiffness, damping, model, exponent):
    """Force [N] a 1-DOF slave at (x, v) applies to one wall at `position` occupying side * (x -
    position) > 0 (side = +1 or -1): side * wall_magnitude."""
    return side * wall_magnitude(side * (x - position), side * v, stiffness, damping, model, exponent)
