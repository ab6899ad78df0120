"""Turn a Scenario into the flat arrays the loop consumes (parameters, inputs, channel schedule)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..blocks.device import r_passivity_margin
from ..blocks.operator import multisine_force
from ..blocks.sensors import encoder_resolution, lowpass_alpha
from ..blocks.trajectory import sinusoids, waypoints
from ..channel.models import ChannelInputError, direction_delays, read_csv_columns
from ..channel.receiver import TDOT_ESTIMATORS
from ..controllers import Controller, get_controller, pack_controller_params
from ..core import layout as L
from ..plants.scenario_plants import check_slave_plant
from ..channel.schedule import held_sequence, ring_size
from ..scenario import config as cfg


class RPassivityWarning(UserWarning):
    """A device violates b + B >= lambda m, the r-passivity condition of its local loop."""


@dataclass(frozen=True)
class RunInputs:
    """Everything one run needs, as arrays: what the loop of engine/loop.py consumes."""

    controller: Controller
    params: np.ndarray  # core/layout.PARAMS
    controller_params: np.ndarray  # the controller's own parameter block
    x_ref: np.ndarray
    v_ref: np.ndarray
    f_script: np.ndarray
    held_fwd: np.ndarray
    held_bwd: np.ndarray
    delay_fwd: np.ndarray
    delay_bwd: np.ndarray
    ring_n: int
    ndof: int = 1  # axes of both devices; the operator arrays hold ndof values per period

    @property
    def n_steps(self) -> int:
        return self.x_ref.shape[0] // self.ndof

    @property
    def columns(self) -> tuple[str, ...]:
        """The trace columns of this run (its controller's, for its number of axes)."""
        return self.controller.columns_for(self.ndof)


def pack_params(sc: cfg.Scenario) -> np.ndarray:
    """Scenario -> the run's parameter vector (core/layout.PARAMS)."""
    p = np.zeros(L.N_PARAMS)
    dt = sc.simulation.dt_s
    p[L.P_DT] = dt
    p[L.P_X_BOUND] = sc.simulation.position_bound_m
    p[L.P_V_BOUND] = sc.simulation.velocity_bound_m_per_s
    p[L.P_TDOT_TAU] = sc.gains.tdot_filter_s
    p[L.P_TDOT_MAX] = sc.gains.tdot_bound
    p[L.P_TDOT_MODE] = TDOT_ESTIMATORS[sc.gains.tdot_estimator]
    p[L.P_SUBSTEPS] = sc.simulation.physics_substeps
    sampled = sc.control.rendering == "sampled"
    p[L.P_SAMPLED] = 1.0 if sampled else 0.0
    nd = sc.simulation.dof
    p[L.P_NDOF] = nd
    for dev, o0, oc in ((sc.master, L.P_MASTER, L.P_MASTER_COUPLING), (sc.slave, L.P_SLAVE, L.P_SLAVE_COUPLING)):
        # each axis its DEVICE block: the scenario's device parameters (isotropic), its per-axis
        # values, or the diagonal of its mass and viscosity matrices
        mass, visc = dev.mass_matrix(nd), dev.viscosity_matrix(nd)
        loc_b, loc_k = dev.local_damping(nd), dev.local_stiffness(nd)
        enc = dev.encoder
        for axis in range(nd):
            o = o0 + axis * L.DEVICE_STRIDE
            block = L.DEVICE.view(p[o:o + L.DEVICE.width])
            block["mass"] = mass[axis][axis]
            block["viscosity"] = visc[axis][axis]
            block["local_damping"] = loc_b[axis]
            block["local_stiffness"] = loc_k[axis]
            block["force_limit"] = dev.force_limit_N
            block["encoder_resolution"] = encoder_resolution(enc.counts_per_rev, enc.pulley_radius_m) if enc.enabled else 0.0
            block["velocity_alpha"] = lowpass_alpha(enc.velocity_cutoff_hz, dt)
            # The built-in plants are exactly the scenario's devices: under ideal-servo rendering the
            # half predicts with that model (a full matrix: its diagonal, docs/ndof.md); a sampled
            # actuator evaluates the command at the sample instant, which is then the half's exact
            # prediction (blocks/device.port_response).
            block["port_model"] = 0.0 if sampled else 1.0
        coupling = L.COUPLING.view(p[oc:oc + L.COUPLING.width])
        pairs = [(i, j) for i in range(nd) for j in range(i + 1, nd)]  # (0, 1), (0, 2), (1, 2) for nd = 3
        m_off = [mass[i][j] for i, j in pairs] + [0.0] * (3 - len(pairs))
        b_off = [visc[i][j] for i, j in pairs] + [0.0] * (3 - len(pairs))
        coupling["mass_offdiag"] = m_off
        coupling["viscosity_offdiag"] = b_off
        coupling["coupled"] = 1.0 if any(m_off) or any(b_off) else 0.0
    op = sc.operator
    p[L.P_OP_HAND] = 1.0 if op.kind == "hand" else 0.0
    p[L.P_OP_K] = op.stiffness_N_per_m
    p[L.P_OP_B] = op.damping_Ns_per_m
    walls = sc.environment.walls
    obstacles = sc.environment.obstacles
    p[L.P_N_WALLS] = len(walls) + len(obstacles)
    for i, w in enumerate(walls):
        o = L.P_WALL0 + L.WALL_STRIDE * i
        block = L.WALL.view(p[o:o + L.WALL.width])
        point, normal = w.geometry(nd)
        block["point"] = point + [0.0] * (L.MAX_DOF - nd)
        block["normal"] = normal + [0.0] * (L.MAX_DOF - nd)
        block["stiffness"] = w.stiffness_N_per_m
        block["damping"] = w.damping_Ns_per_m
        block["model"] = 1.0 if w.model == "hunt-crossley" else 0.0
        block["exponent"] = w.exponent
        block["shape"] = L.SHAPE_PLANE
    for i, ob in enumerate(obstacles, start=len(walls)):
        o = L.P_WALL0 + L.WALL_STRIDE * i
        block = L.WALL.view(p[o:o + L.WALL.width])
        block["point"] = list(ob.center_m) + [0.0] * (L.MAX_DOF - nd)
        block["shape"] = L.SHAPE_SPHERE if ob.shape == "sphere" else L.SHAPE_BOX
        size = [ob.radius_m] * nd if ob.shape == "sphere" else list(ob.half_size_m)
        block["size"] = size + [0.0] * (L.MAX_DOF - nd)
        block["stiffness"] = ob.stiffness_N_per_m
        block["damping"] = ob.damping_Ns_per_m
        block["model"] = 1.0 if ob.model == "hunt-crossley" else 0.0
        block["exponent"] = ob.exponent
    return p


def _min_jerk(s):
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def reference_trajectory(ref: cfg.Reference, t: np.ndarray) -> np.ndarray:
    """Operator reference position [m] at times t."""
    if isinstance(ref, cfg.Sinusoid):
        return ref.offset_m + ref.amplitude_m * np.sin(2 * np.pi * ref.frequency_hz * t + ref.phase_rad)
    if isinstance(ref, cfg.Moves):
        x = np.zeros_like(t)
        start_t, start_x = 0.0, 0.0
        for seg in ref.segments:
            end_t = start_t + seg.duration_s
            target = start_x if seg.to_m is None else seg.to_m
            m = (t >= start_t) & (t < end_t)
            x[m] = start_x + (target - start_x) * _min_jerk((t[m] - start_t) / seg.duration_s)
            start_t, start_x = end_t, target
        x[t >= start_t] = start_x
        return x
    if isinstance(ref, cfg.CsvReference):
        tt, xx = read_reference_csv(ref.path)
        return np.interp(t, tt, xx)
    raise TypeError(ref)


def read_reference_csv(path):
    """Columns t [s] and x [m] of a reference CSV; t must increase (ChannelInputError otherwise)."""
    cols = read_csv_columns(path, "operator.reference.path", ("t", "x"))
    t, x = cols["t"], cols["x"]
    if np.any(np.diff(t) <= 0):
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: t must increase and x be finite")
    return t, x


def check_r_passivity(sc: cfg.Scenario, controller: str) -> list[str]:
    """Warnings for devices that violate b + B >= lambda m under a controller that needs r-passive
    devices (its declaration says so)."""
    if not get_controller(controller).r_passive_devices:
        return []
    lam = sc.gains.lambda_per_s
    out = []
    nd = sc.simulation.dof
    for side, dev in (("master", sc.master), ("slave", sc.slave)):
        if not dev.isotropic:  # matrices: b + B >= lambda m as B_phys + diag(B_i) - lambda M >= 0
            a = np.asarray(dev.viscosity_matrix(nd)) + np.diag(dev.local_damping(nd)) - lam * np.asarray(dev.mass_matrix(nd))
            low = float(np.min(np.linalg.eigvalsh(a)))
            if low < 0:
                out.append(f"{side}: the smallest eigenvalue of b + B - lambda m is {low:g} N s/m < 0; "
                           f"the device is not r-passive")
            continue
        margin = r_passivity_margin(dev.mass_kg, dev.viscosity_Ns_per_m, dev.local_damping_Ns_per_m, lam)
        if margin < 0:
            out.append(
                f"{side}: b + B = {dev.viscosity_Ns_per_m + dev.local_damping_Ns_per_m:g} N s/m < "
                f"lambda m = {lam * dev.mass_kg:g} N s/m; the device is not r-passive"
            )
    return out


def operator_inputs(sc: cfg.Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_ref [m], v_ref [m/s], f_script [N]) of the operator at every control instant; with
    simulation.dof = n > 1, n values per instant (instant after instant): a 1-D reference and the
    forces along operator.direction, a per-axis reference (sinusoids, waypoints, csv-path) as it is."""
    x_ref, v_ref, f_script = _operator_path(sc)
    nd = sc.simulation.dof
    path = sc.operator.kind == "hand" and isinstance(sc.operator.reference, cfg.PATH_REFERENCES)
    if nd == 1 and sc.operator.direction is None and not path:
        return x_ref, v_ref, f_script
    u = np.asarray(sc.operator.unit_direction(nd))
    along = [np.ascontiguousarray(np.outer(a, u)).reshape(-1) for a in (x_ref, v_ref, f_script)]
    if path:
        along[0], along[1] = (np.ascontiguousarray(a).reshape(-1) for a in reference_path(sc))
    return tuple(along)


def reference_path(sc: cfg.Scenario, t: np.ndarray | None = None, csv_columns: dict | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(x_ref [m], v_ref [m/s]) of a per-axis reference at every control instant (or at the times
    t [s]: a live node's block of periods), each of shape (len(t), dof) (blocks/trajectory.py; a CSV
    path interpolated, its velocity given or the difference of x_ref; csv_columns: the file's
    columns read once by read_path_columns, else it is read here). Every value depends only on its
    own instant (and, for a CSV path's differenced velocity, its neighbours), so a block computed
    with one instant of margin on each side is bit for bit the whole run's."""
    ref = sc.operator.reference
    nd = sc.simulation.dof
    dt = sc.simulation.dt_s
    if t is None:
        t = np.arange(sc.n_steps) * dt
    if isinstance(ref, cfg.Sinusoids):
        zero = [0.0] * nd
        return sinusoids(t, ref.amplitude_m, ref.frequency_hz, ref.phase_rad or zero, ref.offset_m or zero)
    if isinstance(ref, cfg.Waypoints):
        w = ref.points
        return waypoints(t, ref.start_m or [0.0] * nd, [p.to_m for p in w], [p.move_s for p in w],
                         [p.hold_s for p in w])
    if isinstance(ref, cfg.CsvPath):
        return read_path_csv(ref.path, nd, t, dt, csv_columns)
    raise TypeError(ref)


def read_path_columns(path, nd: int) -> dict:
    """The columns of a csv-path file: t, x0 .. x{nd-1} and the velocities v0 .. if given."""
    xs = tuple(f"x{i}" for i in range(nd))
    vs = tuple(f"v{i}" for i in range(nd))
    return read_csv_columns(path, "operator.reference.path", ("t",) + xs, vs)


def read_path_csv(path, nd: int, t: np.ndarray, dt: float, cols: dict | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A csv-path reference at times t: columns t, x0 .. x{nd-1} interpolated; v0 .. v{nd-1} if all
    are given, else np.gradient of x_ref. ChannelInputError (one line) if a column is missing or t
    does not increase. cols: the file's columns if already read (read_path_columns)."""
    xs = tuple(f"x{i}" for i in range(nd))
    vs = tuple(f"v{i}" for i in range(nd))
    if cols is None:
        cols = read_path_columns(path, nd)
    tt = cols["t"]
    if np.any(np.diff(tt) <= 0):
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: t must increase")
    given = [c for c in vs if c in cols]
    if given and len(given) != nd:
        raise ChannelInputError(f"operator.reference.path {str(path)!r}: give all of the velocity columns "
                                f"{', '.join(vs)} or none (found {', '.join(given)})")
    x = np.stack([np.interp(t, tt, cols[c]) for c in xs], axis=1)
    if given:
        v = np.stack([np.interp(t, tt, cols[c]) for c in vs], axis=1)
    else:
        v = np.gradient(x, dt, axis=0) if t.size > 1 else np.zeros_like(x)
    return x, v


def _operator_path(sc: cfg.Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_ref, v_ref, f_script) along the operator's direction, one value per control instant."""
    dt = sc.simulation.dt_s
    n = sc.n_steps
    t = np.arange(n) * dt
    op = sc.operator
    if op.kind == "hand" and not isinstance(op.reference, cfg.PATH_REFERENCES):
        x_ref = reference_trajectory(op.reference, t)
        v_ref = np.gradient(x_ref, dt) if n > 1 else np.zeros(n)
    else:
        x_ref = np.zeros(n)
        v_ref = np.zeros(n)
    f_script = np.zeros(n)
    for fs in op.forces:
        f_script[(t >= fs.start_s) & (t < fs.stop_s)] += fs.force_N
    ex = op.excitation
    if ex is not None:  # a known force, added to the scripted ones (held over each period)
        f_script += multisine_force(t, ex.rms_N, ex.f_min_hz, ex.f_max_hz, ex.period_s, ex.start_s)
    return x_ref, v_ref, f_script


def prepare(sc: cfg.Scenario, controller: str | None = None) -> RunInputs:
    """All arrays of one run. Raises UnknownController / ChannelInputError on bad input, and
    PlantConfigError for a slave plant object that cannot be built (a MuJoCo model, joint or
    sensor that is not there, MuJoCo not installed): it is built once and closed here, as a sweep
    does, so that a command refuses it before its status line."""
    name = controller or sc.controller
    check_slave_plant(sc, pack_params(sc))
    ctrl = get_controller(name).for_mode(sc.passivity.mode)
    for msg in check_r_passivity(sc, name):
        warnings.warn(msg, RPassivityWarning, stacklevel=2)
    dt = sc.simulation.dt_s
    n = sc.n_steps
    x_ref, v_ref, f_script = operator_inputs(sc)
    ring_n = ring_size(sc.channel.max_delay_s, dt)
    seed = sc.simulation.seed
    d_f = direction_delays(sc, "forward", seed, n)
    d_b = direction_delays(sc, "backward", seed, n)
    return RunInputs(
        controller=ctrl, params=pack_params(sc), controller_params=pack_controller_params(ctrl, sc), x_ref=x_ref, v_ref=v_ref, f_script=f_script,
        held_fwd=held_sequence(d_f, dt, ring_n), held_bwd=held_sequence(d_b, dt, ring_n),
        delay_fwd=d_f, delay_bwd=d_b, ring_n=ring_n, ndof=sc.simulation.dof,
    )
