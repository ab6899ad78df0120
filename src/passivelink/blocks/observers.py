"""Power and energy observers.

Sign conventions (docs/trace.md): power into the channel at the master port is f_m r_m (f_m is the slave
force received after T2; the master device feels -f_m); power out of the channel at the slave port is
f_s r_sd. The paper's eq 27 writes the master velocity; an r-passive channel carries r, so r_m is
used. With these signs eq 27 + eq 28 equals eq 16 exactly (tests/test_paper_equations.py).

Divisions: a quantity divided by a parameter is written as a product with the parameter's
reciprocal. The reciprocal does not depend on the state, so the processor computes it early and
the state's chain through the period (state -> observer -> PC gain -> device step -> next state)
holds a multiplication (~4 cycles) where it held a division (~14). The period is bound by that
chain: with the same change in blocks/passivity.py, blocks/device.py and channel/receiver.py,
the batch kernel ran ~8 % faster (docs/benchmarks.md). The values differ from the divided form
in the last bit at most per operation; every engine runs these same functions.
"""

from ..core.jit import jitable


@jitable
def power_observer_master(f_m, r_m, tdot2, b):
    """Eq 27: P_m^o = f_m^2/b - (f_m - b r_m)^2/(2b) - Tdot2 f_m^2/(2b)  [W].

    With the reciprocal of b (see the module docstring, "Divisions")."""
    e = f_m - b * r_m
    inv_b = 1.0 / b
    half = 0.5 * inv_b
    return f_m * f_m * inv_b - e * e * half - tdot2 * f_m * f_m * half


@jitable
def power_observer_slave(f_s, r_sd, tdot1, b):
    """Eq 28: P_s^o = b r_sd^2 - (f_s + b r_sd)^2/(2b) - (b/2) Tdot1 r_sd^2  [W].

    With the reciprocal of 2b (see the module docstring, "Divisions")."""
    e = f_s + b * r_sd
    return b * r_sd * r_sd - e * e * (0.5 / b) - 0.5 * b * tdot1 * r_sd * r_sd


@jitable
def dissipated_power(f_m, v_m, f_s, v_sd, tdot1, tdot2, b):
    """Eq 16: P_diss written with the signals at both ports (for checking eq 26 = eq 27 + eq 28)."""
    em = f_m - b * v_m
    es = f_s + b * v_sd
    return (f_m * f_m / b - em * em / (2.0 * b) + b * v_sd * v_sd - es * es / (2.0 * b)
            - tdot2 * f_m * f_m / (2.0 * b) - 0.5 * b * tdot1 * v_sd * v_sd)


@jitable
def split_energy(e_in, e_out, power, dt):
    """TDPA bookkeeping: add power*dt to the incoming or outgoing energy by its sign.

    `power` is positive when energy flows into the channel at this port. Returns (E_in, E_out).
    """
    if power >= 0.0:
        return e_in + power * dt, e_out
    return e_in, e_out - power * dt
