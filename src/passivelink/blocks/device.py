"""1-DOF device, eq 22-24: m x'' + b x' = f_con + f_ext, f_con = -B x' - K x + f (eq 23-24).

Integration: backward Euler on every linear term (physical viscosity, eq 24 local feedback, the
controller's own-state gains, the operator's hand), explicit on the rest. A 0.01 kg device with
10 N s/m viscosity has a 1 ms time constant -- equal to the control period -- so an explicit step
would make the integrator, not the model, decide stability. With the implicit step the damping
terms are unconditionally stable and dissipative; the device still sees every force as a
zero-order hold over the period.
"""

import math

import numpy as np

from ..core.jit import jitable
from ..core.layout import D_LOC_B, D_MASS, D_PORT_MODEL, D_VISC, DEVICE_STRIDE


@jitable
def device_step(x, v, mass, damping, stiffness, force, dt):
    """Advance one period with F = force - damping*v' - stiffness*x' (primed: end of period).

    Args are SI: x [m], v [m/s], mass [kg], damping [N s/m], stiffness [N/m], force [N], dt [s].
    Returns (x', v'). Solves m (v' - v)/dt = force - damping v' - stiffness (x + dt v').
    With the reciprocal of the coefficient: for gains that do not change over a run (the slave's
    r-controller, the port prediction) it does not depend on the state, so the division leaves
    the period's chain of dependent operations (blocks/observers.py, "Divisions").
    """
    inv_coef = 1.0 / (mass + dt * damping + dt * dt * stiffness)
    v1 = (mass * v + dt * (force - stiffness * x)) * inv_coef
    return x + dt * v1, v1


@jitable
def actuated_step(x, v, mass, viscosity, k_ext, c_ext, f_ext, f0, c_act, k_act, f_max, dt):
    """Device step with a saturating actuator.

    The actuator renders the impedance command F_act = f0 - c_act v' - k_act x' (a controller's
    feed-forward force plus the gains that act on the device's own state, eq 24/25/29). Passive
    external terms (operator hand, environment) enter as f_ext - c_ext v' - k_ext x'.
    If |F_act| would exceed f_max, the step is redone with F_act held at +-f_max.
    Returns (x', v', F_act applied [N]).
    """
    x1, v1 = device_step(x, v, mass, viscosity + c_ext + c_act, k_ext + k_act, f_ext + f0, dt)
    f_act = f0 - c_act * v1 - k_act * x1
    if f_act > f_max or f_act < -f_max:
        f_act = f_max if f_act > 0.0 else -f_max
        x1, v1 = device_step(x, v, mass, viscosity + c_ext, k_ext, f_ext + f_act, dt)
    return x1, v1, f_act


@jitable
def solve_spd(nd, a00, a01, a02, a11, a12, a22, b0, b1, b2):
    """The solution (y0, y1, y2) of A y = b for a symmetric positive definite A of nd <= 3 axes
    (a_ij upper triangle; entries of axes >= nd are ignored), by Gaussian elimination without
    pivoting (stable for SPD). nd = 1 is b0 times the reciprocal of a00, as device_step computes
    v' (the pivots' reciprocals throughout, so that a diagonal system gives device_step's doubles)."""
    inv00 = 1.0 / a00
    if nd == 1:
        return b0 * inv00, 0.0, 0.0
    l10 = a01 * inv00
    a11 = a11 - l10 * a01
    b1 = b1 - l10 * b0
    if nd == 2:
        y1 = b1 * (1.0 / a11)
        return (b0 - a01 * y1) * inv00, y1, 0.0
    l20 = a02 * inv00
    a12 = a12 - l10 * a02
    a22 = a22 - l20 * a02
    b2 = b2 - l20 * b0
    inv11 = 1.0 / a11
    l21 = a12 * inv11
    a22 = a22 - l21 * a12
    b2 = b2 - l21 * b1
    y2 = b2 * (1.0 / a22)
    y1 = (b1 - a12 * y2) * inv11
    return (b0 - a01 * y1 - a02 * y2) * inv00, y1, y2


@jitable
def _row(nd, i, x, v, mass, damping, stiffness, force, dt):
    """Row i of coupled_step's system: (a_ii, a_i,i+1, a_i,i+2, b_i) (entries beyond nd are 0).
    The diagonal terms come first and the off-diagonal ones are added after, so that a diagonal
    mass and a diagonal damping give the doubles of device_step (adding an exact 0.0 is exact)."""
    sx = stiffness[i, 0] * x[0]
    for j in range(1, nd):
        sx += stiffness[i, j] * x[j]
    mv = mass[i, i] * v[i]
    for j in range(nd):
        if j != i:
            mv += mass[i, j] * v[j]
    b = mv + dt * (force[i] - sx)
    a_ii = mass[i, i] + dt * damping[i, i] + dt * dt * stiffness[i, i]
    a_1 = mass[i, i + 1] + dt * damping[i, i + 1] + dt * dt * stiffness[i, i + 1] if i + 1 < nd else 0.0
    a_2 = mass[i, i + 2] + dt * damping[i, i + 2] + dt * dt * stiffness[i, i + 2] if i + 2 < nd else 0.0
    return a_ii, a_1, a_2, b


@jitable
def coupled_step(nd, x, v, mass, damping, stiffness, force, dt, x1, v1):
    """device_step in nd <= 3 axes with coupling (eq 22 with a mass matrix): advance one period
    with M v' = force - D v' - S x'. mass M: symmetric positive definite; damping D and stiffness
    S: symmetric positive semidefinite (3 x 3 arrays, the first nd x nd used); force, x, v: arrays
    of nd (SI). Writes x1, v1.

    Solves (M + dt D + dt^2 S) v' = M v + dt (force - S x), x' = x + dt v' (backward Euler, as
    device_step; for nd = 1, and for diagonal M, D and S, the same arithmetic in the same order,
    so the same doubles)."""
    a00, a01, a02, b0 = _row(nd, 0, x, v, mass, damping, stiffness, force, dt)
    a11 = a12 = a22 = b1 = b2 = 0.0
    if nd > 1:
        a11, a12, _, b1 = _row(nd, 1, x, v, mass, damping, stiffness, force, dt)
    if nd > 2:
        a22, _, _, b2 = _row(nd, 2, x, v, mass, damping, stiffness, force, dt)
    y0, y1, y2 = solve_spd(nd, a00, a01, a02, a11, a12, a22, b0, b1, b2)
    v1[0] = y0
    if nd > 1:
        v1[1] = y1
    if nd > 2:
        v1[2] = y2
    for i in range(nd):
        x1[i] = x[i] + dt * v1[i]


@jitable
def impedance_response(x, v, mass, viscosity, c_act, k_act, f_ext, dt, c_ext=0.0, k_ext=0.0):
    """How the force an impedance command renders depends on its feed-forward part.

    For F = f0 - c_act v' - k_act x' applied over one period (device_step), F is affine in f0:
    F = rho f0 + f_free. Computed by stepping the device for f0 = 0 and f0 = 1 -- the same
    equation, not a second copy of it. A controller uses this to know, at the sample instant,
    the force it will actually apply (its observers and PCs then see the real port force).
    Returns (rho, f_free [N]).
    External passive terms (an environment in contact) act as f_ext - c_ext v' - k_ext x'.
    """
    xa, va = device_step(x, v, mass, viscosity + c_ext + c_act, k_ext + k_act, f_ext, dt)
    xb, vb = device_step(x, v, mass, viscosity + c_ext + c_act, k_ext + k_act, f_ext + 1.0, dt)
    fa = -c_act * va - k_act * xa
    fb = 1.0 - c_act * vb - k_act * xb
    return fb - fa, fa


@jitable
def port_response(dev, x, v, c_act, k_act, env_f0, env_c, env_k, dt):
    """(rho, f_free [N]): the force an impedance command (f0, c_act, k_act) renders, F = rho f0 + f_free.

    dev: the device's parameter block (core/layout.DEVICE); (x, v): the measured state; the
    environment's reaction over the period is f_e = env_f0 + env_c v' + env_k x' (what the plant
    tells the controller about its contact). With a nominal port model (dev port_model = 1) the
    prediction steps the nominal device (impedance_response); without one the half assumes the
    actuator evaluates the command at the sample instant, F = f0 - c_act v - k_act x, as a
    force-only driver does (plants/base.ForceDevice).
    """
    if dev[D_PORT_MODEL] > 0.0:
        return impedance_response(x, v, dev[D_MASS], dev[D_VISC], c_act, k_act, -env_f0, dt, env_c, env_k)
    return 1.0, -c_act * v - k_act * x


@jitable
def saturate(f, f_max):
    """The force an actuator limited to +-f_max applies when asked for f."""
    if f > f_max:
        return f_max
    if f < -f_max:
        return -f_max
    return f


@jitable
def r_passivity_margin(mass, viscosity, local_damping, lam):
    """Device r-passivity condition: b + B >= lambda m (section II-C). Returns b + B - lambda m."""
    return viscosity + local_damping - lam * mass


def zoh_damping_limit(mass, viscosity, dt):
    """Largest velocity gain c [N s/m] a digital controller renders stably on a mass-damper (m, b)
    through a zero-order hold of period dt, from the sampled velocity: the closed loop
    v_{k+1} = (a - (1 - a) c/b) v_k, a = exp(-b dt/m), is stable iff c < b (1 + a)/(1 - a).
    (About 21.6 N s/m for the 10 g, 10 N s/m device of Table I at 1 kHz; -> 2m/dt for b -> 0.)"""
    if viscosity <= 0.0:
        return 2.0 * mass / dt
    a = math.exp(-viscosity * dt / mass)
    return viscosity * (1.0 + a) / (1.0 - a)


def device_zoh_damping_limit(mass, viscosity, dt):
    """zoh_damping_limit of a device given its mass and viscosity matrices (n x n, lists or arrays):
    a diagonal device's axes are independent, so the smallest closed-form limit of its axes (for an
    isotropic device exactly zoh_damping_limit of its scalars); a full one zoh_damping_limit_matrix."""
    m = np.atleast_2d(np.asarray(mass, dtype=float))
    b = np.atleast_2d(np.asarray(viscosity, dtype=float))
    off = ~np.eye(m.shape[0], dtype=bool)
    if not (np.any(m[off]) or np.any(b[off])):
        return min(zoh_damping_limit(float(m[i, i]), float(b[i, i]), dt) for i in range(m.shape[0]))
    return zoh_damping_limit_matrix(m, b, dt)


@jitable
def largest_local_damping(devs, nd):
    """The largest eq 24 local damping B_i [N s/m] over the nd axes of a device's DEVICE blocks
    (devs: axis after axis): what a vector-mode PC, one gain on every axis, must leave room above."""
    b = devs[D_LOC_B]
    for i in range(1, nd):
        if devs[i * DEVICE_STRIDE + D_LOC_B] > b:
            b = devs[i * DEVICE_STRIDE + D_LOC_B]
    return b


def zoh_damping_limit_matrix(mass, viscosity, dt, rel_tol=1e-12):
    """zoh_damping_limit for a device of n axes with mass matrix M and viscosity matrix B (n x n,
    SPD and symmetric PSD): the largest scalar velocity gain c, rendered on every axis (c I) from
    the sampled velocity through a zero-order hold of period dt, that keeps the sampled loop
    stable. Over a period the device M v' = -B v - c v_k maps v_k to v_{k+1} = (Phi - c Gamma) v_k,
    (Phi, Gamma) the exact zero-order-hold discretisation of v' = -M^-1 B v + M^-1 u (the matrix
    exponential of [[-M^-1 B, M^-1], [0, 0]] dt); the limit is where the spectral radius of
    Phi - c Gamma reaches 1, found by bisection (relative tolerance rel_tol).
    For n = 1 it is the closed form zoh_damping_limit; for M and B with a common eigenbasis (a
    rotated diagonal device) it is the smallest limit of the eigen-axes (tests/test_ndof_devices.py)."""
    from scipy.linalg import expm

    m = np.atleast_2d(np.asarray(mass, dtype=float))
    b = np.atleast_2d(np.asarray(viscosity, dtype=float))
    n = m.shape[0]
    minv = np.linalg.inv(m)
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -minv @ b * dt
    big[:n, n:] = minv * dt
    e = expm(big)
    phi, gamma = e[:n, :n], e[:n, n:]  # v_{k+1} = phi v_k + gamma u_k for a held force u_k

    def radius(c):
        return float(np.max(np.abs(np.linalg.eigvals(phi - c * gamma))))

    lo, hi = 0.0, 2.0 * float(np.max(np.linalg.eigvalsh(m))) / dt + 1.0
    while radius(hi) < 1.0:
        hi *= 2.0
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def sampled_wall_loop(mass, viscosity, dt, substeps, stiffness, damping):
    """Closed-loop matrix A of a sampled virtual wall on the built-in device: x_{k+1} = A x_k.

    The device (mass [kg], viscosity [N s/m]) is advanced by `substeps` backward-Euler steps
    h = dt/substeps under a force held over the period (device_step with no gains): one sub-step
    maps (x, v, F) to v' = (m v + h F)/(m + h b), x' = x + h v', a linear map S, and a period is
    M = S^substeps. With the wall F_k = -K x_k - B v_k from the state sampled at t_k (ideal
    sensing, a bilateral wall at 0), A = M[:2, :2] + M[:2, 2] [-K, -B]. The exact discrete-time
    oracle of the Z-width (maps/zwidth.py, tests/test_virtual_wall.py).
    """
    h = dt / substeps
    d = mass + h * viscosity
    S = np.array([[1.0, h * mass / d, h * h / d],
                  [0.0, mass / d, h / d],
                  [0.0, 0.0, 1.0]])
    M = np.linalg.matrix_power(S, substeps)
    return M[:2, :2] + np.outer(M[:2, 2], [-stiffness, -damping])


def sampled_wall_spectral_radius(mass, viscosity, dt, substeps, stiffness, damping):
    """Spectral radius of sampled_wall_loop: the wall is stable iff it is < 1. With K = 0 the
    position is a pure integrator (eigenvalue 1 whatever B), so it is that of the velocity loop
    alone, |A[1, 1]|."""
    A = sampled_wall_loop(mass, viscosity, dt, substeps, stiffness, damping)
    if stiffness == 0.0:
        return abs(float(A[1, 1]))
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def zoh_passivity_margin(viscosity, stiffness, damping, dt):
    """Colgate & Schenkel (1997): a virtual wall K + B (1 - z^-1)/T rendered through a zero-order
    hold of period T on a device with physical damping b is passive iff b > K T/2 + |B|.
    Returns b - K T/2 - |B| [N s/m] (passive iff > 0). Exact for the backward-difference velocity;
    at B = 0 it does not depend on how velocity is sensed."""
    return viscosity - 0.5 * stiffness * dt - abs(damping)


def sampled_wall_gain_limit(mass, viscosity, dt, substeps, *, stiffness=None, damping=None):
    """The wall gain at which sampled_wall_spectral_radius reaches 1: the stiffness K [N/m] for a
    given damping B (pass `damping`), or the damping B [N s/m] for a given K (pass `stiffness`).
    Bisection to float resolution (80 halvings), from the gain 0 (stable for these devices)."""
    if (stiffness is None) == (damping is None):
        raise ValueError("give exactly one of stiffness, damping")
    if stiffness is None:
        def rho(g):
            return sampled_wall_spectral_radius(mass, viscosity, dt, substeps, g, damping)
    else:
        def rho(g):
            return sampled_wall_spectral_radius(mass, viscosity, dt, substeps, stiffness, g)
    lo, hi = 0.0, 1.0
    while rho(hi) < 1.0:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    return 0.5 * (lo + hi)
