"""Remote environment: free space or unilateral walls.

f_e is the force the slave applies to the environment (positive along +x); the environment pushes
the slave with -f_e. A wall only pushes: its force is clipped at zero when the damping term would
pull (Kelvin-Voigt) and vanishes out of contact.
"""

from ..core.jit import jitable
from ..core.layout import P_N_WALLS, P_WALL0, W_B, W_EXP, W_K, W_MODEL, W_POS, W_SIDE, WALL_STRIDE


@jitable
def wall_force(x, v, position, side, stiffness, damping, model, exponent):
    """Force [N] the slave applies to one wall (sign along +x).

    side = +1: the wall occupies x > position; side = -1: x < position.
    model 0: Kelvin-Voigt k d + c d'; model 1: Hunt-Crossley k d^n + c d^n d' (d = penetration).
    """
    d = side * (x - position)
    if d <= 0.0:
        return 0.0
    dd = side * v
    if model == 1.0:
        dn = d ** exponent
        mag = stiffness * dn + damping * dn * dd
    else:
        mag = stiffness * d + damping * dd
    if mag < 0.0:
        mag = 0.0
    return side * mag


@jitable
def environment_force(p, x, v):
    """Total force [N] the slave applies to all walls of the scenario parameters `p`."""
    f = 0.0
    for i in range(int(p[P_N_WALLS])):
        o = P_WALL0 + WALL_STRIDE * i
        f += wall_force(x, v, p[o + W_POS], p[o + W_SIDE], p[o + W_K], p[o + W_B], p[o + W_MODEL], p[o + W_EXP])
    return f


@jitable
def wall_terms(p, x, v):
    """Walls in contact at the start of a period as a linear impedance, for an implicit step.

    Returns (f0, c, k, side): over the period the slave applies f_e = f0 + c v' + k x' to the
    walls (the environment pushes it with -f_e), side = +1/-1 of the wall in contact (0: none).
    Kelvin-Voigt is linear already (f_e = k (x - pos) + c v on either side); Hunt-Crossley is
    linearised at the penetration d0: k d^n ~ k d0^n + k n d0^(n-1) (d - d0), c d^n d' ~ c d0^n d'.
    Integrating the wall implicitly keeps stiff contact passive at 1 kHz; an explicit wall force
    on 10 g would inject energy above about 4 m/dt^2 = 40 kN/m.
    """
    f0 = 0.0
    c = 0.0
    k = 0.0
    side_in = 0.0
    for i in range(int(p[P_N_WALLS])):
        o = P_WALL0 + WALL_STRIDE * i
        pos = p[o + W_POS]
        side = p[o + W_SIDE]
        d = side * (x - pos)
        if d <= 0.0:
            continue
        kw = p[o + W_K]
        bw = p[o + W_B]
        if p[o + W_MODEL] == 1.0:
            n = p[o + W_EXP]
            dn = d ** n
            k_lin = kw * n * d ** (n - 1.0)
            f0 += side * kw * dn - k_lin * x
            c += bw * dn
            k += k_lin
        else:
            f0 += -kw * pos
            c += bw
            k += kw
        side_in = side
    return f0, c, k, side_in
