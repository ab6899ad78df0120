"""The operator's hand on the master device.

A hand tracking a reference is a spring-damper (stiffness K_h, damping B_h) pulling the master
towards (x_ref, v_ref), plus any scripted force. The hand is physical, so its gains act on the
device's end-of-period state like the other linear terms (blocks/device.py).
"""

from ..core.jit import jitable
from .device import actuated_step


@jitable
def hand_step(x, v, mass, viscosity, k_h, b_h, f_script, x_ref, v_ref, f0, c, k, f_max, dt):
    """Master device over one period held by the hand, with the actuator command (f0, c, k).

    f_h = f_script + K_h (x_ref - x') + B_h (v_ref - v') [N]. Returns (x', v', F_act, f_h).
    """
    f_ext = f_script + k_h * x_ref + b_h * v_ref
    x1, v1, fa = actuated_step(x, v, mass, viscosity, k_h, b_h, f_ext, f0, c, k, f_max, dt)
    return x1, v1, fa, f_script + k_h * (x_ref - x1) + b_h * (v_ref - v1)
