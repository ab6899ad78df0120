"""Remote environment: free space or unilateral walls.

f_e is the force the slave applies to the environment (positive along +x); the environment pushes
the slave with -f_e. A wall only pushes: its force is clipped at zero when the damping term would
pull (Kelvin-Voigt) and vanishes out of contact.
"""

from .._jit import jitable
from ..arch.layout import P_N_WALLS, P_WALL0, W_B, W_EXP, W_K, W_MODEL, W_POS, W_SIDE, WALL_STRIDE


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
