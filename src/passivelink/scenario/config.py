"""Typed scenario configuration (pydantic), loaded from TOML.

Every field is SI and carries its unit in its name or description. Unknown keys are errors.
A scenario holds everything a run needs, its seed included: same scenario, same trace.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Union

from dataclasses import dataclass

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..core.layout import MAX_DOF, N_COLUMNS
from .overrides import ScenarioError, apply_override, format_error



@dataclass(frozen=True)
class Range:
    """The physically meaningful range of a numeric field, stated in its validation errors.

    `low`/`high` are inclusive unless `low_open`/`high_open`; `inf_ok` also admits +inf ("no
    limit"). NaN never passes. The bounds are generous (a device of 1 ug to 1,000 t, a wall up to
    1e15 N/m) and exist so that no accepted value overflows a float product or sizes an allocation.
    """

    low: float | int
    high: float | int
    unit: str = ""
    low_open: bool = False
    high_open: bool = False
    inf_ok: bool = False

    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        lo, hi = ("(" if self.low_open else "["), (")" if self.high_open else "]")
        return f"{lo}{_num(self.low)}, {_num(self.high)}{hi}{unit}" + (" or inf" if self.inf_ok else "")

    def number_only(self, v):
        """A number field takes a number: not true/false (pydantic would read 1.0) nor a string such
        as "0.5" (a TOML string where a number was meant is a mistake worth naming)."""
        if isinstance(v, (bool, str)):
            raise ValueError(f"must be a valid number in {self.text()}, not a {type(v).__name__}")
        return v

    def check(self, v):
        if self.inf_ok and v == math.inf:
            return v
        if not (self.low < v if self.low_open else self.low <= v) or \
                not (v < self.high if self.high_open else v <= self.high):
            raise ValueError(f"must be in {self.text()}")
        return v


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def bounded(low, high, unit: str = "", *, low_open=False, high_open=False, inf_ok=False, kind=float):
    """A float (or int) field restricted to a Range; the Range is kept in the field's metadata so
    the loader can state it in every error about that field (a type error included)."""
    r = Range(low, high, unit, low_open, high_open, inf_ok)
    extra = {"allow_inf_nan": True} if inf_ok else {}
    return Annotated[kind, Field(**extra), BeforeValidator(r.number_only), AfterValidator(r.check), r]


# true/false only (pydantic would otherwise read 1, "yes", "off")
Flag = Annotated[bool, Field(strict=True)]


def field_range(model, name: str) -> Range | None:
    """The Range of field `name` of `model` (None if it has none)."""
    field = getattr(model, "model_fields", {}).get(name)
    for m in getattr(field, "metadata", ()):
        if isinstance(m, Range):
            return m
    return None


# The bounds every field of a kind shares (SI).
LENGTH_MAX_M = 1e3  # positions, amplitudes, bounds: beyond a kilometre nothing is a teleoperator
TIME_MAX_S = 1e7  # durations and instants (~116 days)
DELAY_MAX_S = 3600.0  # a delay of an hour
FREQ_MAX_HZ = 1e6
STIFF_MAX = 1e15  # N/m
DAMP_MAX = 1e9  # N s/m
FORCE_MAX_N = 1e9
Length = bounded(-LENGTH_MAX_M, LENGTH_MAX_M, "m")
Stiffness = bounded(0, STIFF_MAX, "N/m")
Damping = bounded(0, DAMP_MAX, "N s/m")
DelayS = bounded(0, DELAY_MAX_S, "s")
FreqHz = bounded(0, FREQ_MAX_HZ, "Hz")
Prob = bounded(0, 1)
NAME_MAX = 128
FilePath = Annotated[Path, BeforeValidator(lambda p: _check_path_text(p)), AfterValidator(lambda p: _check_path(p))]


def _check_name(name: str) -> str:
    """A scenario name is the folder of its outputs (out/<name>/...): printable, without a path
    separator, not '.' or '..', at most NAME_MAX characters."""
    if not 1 <= len(name) <= NAME_MAX or name in (".", "..") or "/" in name or "\\" in name or \
            any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise ValueError(f"must be 1 to {NAME_MAX} printable characters without '/' or '\\', not '.' or '..'")
    return name


def _check_path_text(p):
    if isinstance(p, str) and not p.strip():
        raise ValueError("must be a file path, not empty")
    return p


def _check_path(p: Path) -> Path:
    text = str(p)
    if "\x00" in text:
        raise ValueError("must not contain a NUL byte")
    if not text or len(text) > 4096:
        raise ValueError("must be a file path of 1 to 4096 characters")
    return p


def _ordered(model, low: str, high: str):
    """Validation shared by the bounded distributions: `high` must not be below `low`."""
    if getattr(model, high) < getattr(model, low):
        raise ValueError(f"{high} must be >= {low}")
    return model


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


# --- devices -----------------------------------------------------------------------------------
class Encoder(Strict):
    """Optional incremental encoder on a pulley; velocity then comes from filtered differences."""

    enabled: Flag = False
    counts_per_rev: bounded(1, 10**9, kind=int) = 32000  # the paper's rig: 32,000 PPR
    pulley_radius_m: bounded(0, 10, "m", low_open=True) = 0.013  # the paper's rig: R = 13 mm
    velocity_cutoff_hz: bounded(0, FREQ_MAX_HZ, "Hz", low_open=True, inf_ok=True) = 100.0  # first-order low-pass on the backward difference (inf: none)


Mass = bounded(1e-9, 1e6, "kg")
PerAxis = lambda item: Annotated[list[item], Field(min_length=1, max_length=MAX_DOF)]  # noqa: E731
Matrix = Annotated[list[Annotated[list[bounded(-1e9, 1e9)], Field(min_length=1, max_length=MAX_DOF)]],
                   Field(min_length=1, max_length=MAX_DOF)]
SYMMETRY_RTOL = 1e-12  # |a_ij - a_ji| allowed, relative to the largest entry (the matrix used is (A + A^T)/2)


def _cholesky_pivots(a: list[list[float]]) -> list[float]:
    """The pivots of the Cholesky factorisation of the symmetric matrix a (all > 0 iff a is
    positive definite; a pivot <= 0 stops the factorisation and is returned last)."""
    n = len(a)
    low = [[0.0] * n for _ in range(n)]
    pivots = []
    for j in range(n):
        d = a[j][j] - math.fsum(low[j][k] ** 2 for k in range(j))
        pivots.append(d)
        if d <= 0.0:
            return pivots
        low[j][j] = math.sqrt(d)
        for i in range(j + 1, n):
            low[i][j] = (a[i][j] - math.fsum(low[i][k] * low[j][k] for k in range(j))) / low[j][j]
    return pivots


def _symmetric(name: str, a: list[list[float]]) -> list[list[float]]:
    """a as a symmetric matrix ((a + a^T)/2); ValueError naming `name` unless square and symmetric."""
    n = len(a)
    if any(len(row) != n for row in a):
        raise ValueError(f"{name} must be square: {n} rows of {n} numbers, got rows of {[len(r) for r in a]}")
    scale = max(abs(x) for row in a for x in row)
    for i in range(n):
        for j in range(i + 1, n):
            if abs(a[i][j] - a[j][i]) > SYMMETRY_RTOL * scale:
                raise ValueError(f"{name} must be symmetric: entry [{i}][{j}] = {a[i][j]:g}, [{j}][{i}] = {a[j][i]:g}")
    return [[0.5 * (a[i][j] + a[j][i]) for j in range(n)] for i in range(n)]


_DEVICE_PER_AXIS = ("mass_per_axis_kg", "viscosity_per_axis_Ns_per_m", "local_damping_per_axis_Ns_per_m",
                    "local_stiffness_per_axis_N_per_m")
_DEVICE_MATRICES = ("mass_matrix_kg", "viscosity_matrix_Ns_per_m")


class Device(Strict):
    """A device, eq 22-24: isotropic (every axis has mass_kg, viscosity_Ns_per_m, ...), diagonal
    (per-axis values) or with full mass and viscosity matrices (docs/ndof.md)."""

    mass_kg: Mass = 0.01
    viscosity_Ns_per_m: Damping = 10.0  # physical b_i of eq 22
    local_damping_Ns_per_m: Damping = 0.0  # B_i of eq 24 (local feedback)
    local_stiffness_N_per_m: Stiffness = 0.0  # K_i of eq 24 (local feedback)
    force_limit_N: bounded(0, FORCE_MAX_N, "N", low_open=True, inf_ok=True) = math.inf  # actuator saturation
    encoder: Encoder = Encoder()
    # n-DOF, a diagonal device: the mass of each axis (simulation.dof values), instead of mass_kg on every axis
    mass_per_axis_kg: PerAxis(Mass) | None = None
    # n-DOF: the physical viscosity of each axis, instead of viscosity_Ns_per_m on every axis
    viscosity_per_axis_Ns_per_m: PerAxis(Damping) | None = None
    # n-DOF: the eq 24 local damping of each axis, instead of local_damping_Ns_per_m on every axis
    local_damping_per_axis_Ns_per_m: PerAxis(Damping) | None = None
    # n-DOF: the eq 24 local stiffness of each axis, instead of local_stiffness_N_per_m on every axis
    local_stiffness_per_axis_N_per_m: PerAxis(Stiffness) | None = None
    # n-DOF: a full mass matrix M of eq 22 (simulation.dof rows of simulation.dof numbers; symmetric
    # positive definite), instead of mass_kg / mass_per_axis_kg; its off-diagonal entries couple the axes
    mass_matrix_kg: Matrix | None = None
    # n-DOF: a full viscosity matrix B of eq 22 (symmetric positive semidefinite), instead of
    # viscosity_Ns_per_m / viscosity_per_axis_Ns_per_m
    viscosity_matrix_Ns_per_m: Matrix | None = None

    @model_validator(mode="after")
    def _matrices(self):
        for per_axis, matrix in (("mass_per_axis_kg", "mass_matrix_kg"),
                                 ("viscosity_per_axis_Ns_per_m", "viscosity_matrix_Ns_per_m")):
            if getattr(self, per_axis) is not None and getattr(self, matrix) is not None:
                raise ValueError(f"give {per_axis} or {matrix}, not both")
        if self.mass_matrix_kg is not None:
            m = _symmetric("mass_matrix_kg", self.mass_matrix_kg)
            piv = _cholesky_pivots(m)
            if piv[-1] <= 0.0 or any(m[i][i] < 1e-9 for i in range(len(m))):
                raise ValueError("mass_matrix_kg must be positive definite (every eigenvalue > 0, "
                                 "diagonal entries >= 1e-09 kg)")
        if self.viscosity_matrix_Ns_per_m is not None:
            b = _symmetric("viscosity_matrix_Ns_per_m", self.viscosity_matrix_Ns_per_m)
            scale = max(abs(x) for row in b for x in row) or 1.0
            # positive semidefinite: B + eps I positive definite for a rounding-sized eps
            shifted = [[b[i][j] + (1e-12 * scale if i == j else 0.0) for j in range(len(b))] for i in range(len(b))]
            if _cholesky_pivots(shifted)[-1] <= 0.0:
                raise ValueError("viscosity_matrix_Ns_per_m must be positive semidefinite (no eigenvalue < 0)")
        if self.mass_matrix_kg is not None and self.viscosity_matrix_Ns_per_m is not None and \
                len(self.mass_matrix_kg) != len(self.viscosity_matrix_Ns_per_m):
            raise ValueError(f"mass_matrix_kg is {len(self.mass_matrix_kg)} x {len(self.mass_matrix_kg)}, "
                             f"viscosity_matrix_Ns_per_m {len(self.viscosity_matrix_Ns_per_m)} x "
                             f"{len(self.viscosity_matrix_Ns_per_m)}")
        return self

    @property
    def isotropic(self) -> bool:
        """Every axis has the scalar parameters (no per-axis values, no matrices)."""
        return all(getattr(self, f) is None for f in _DEVICE_PER_AXIS + _DEVICE_MATRICES)

    def mass_matrix(self, ndof: int) -> list[list[float]]:
        """M [kg] of eq 22, ndof x ndof."""
        return self._matrix(ndof, "mass_matrix_kg", "mass_per_axis_kg", self.mass_kg)

    def viscosity_matrix(self, ndof: int) -> list[list[float]]:
        """B [N s/m] of eq 22, ndof x ndof."""
        return self._matrix(ndof, "viscosity_matrix_Ns_per_m", "viscosity_per_axis_Ns_per_m", self.viscosity_Ns_per_m)

    def local_damping(self, ndof: int) -> list[float]:
        """B_i [N s/m] of eq 24, one per axis."""
        return self._axes(ndof, "local_damping_per_axis_Ns_per_m", self.local_damping_Ns_per_m)

    def local_stiffness(self, ndof: int) -> list[float]:
        """K_i [N/m] of eq 24, one per axis."""
        return self._axes(ndof, "local_stiffness_per_axis_N_per_m", self.local_stiffness_N_per_m)

    def _axes(self, ndof, per_axis, scalar) -> list[float]:
        values = getattr(self, per_axis)
        return [float(x) for x in values] if values is not None else [float(scalar)] * ndof

    def _matrix(self, ndof, matrix, per_axis, scalar) -> list[list[float]]:
        if getattr(self, matrix) is not None:
            return _symmetric(matrix, getattr(self, matrix))
        diag = self._axes(ndof, per_axis, scalar)
        return [[diag[i] if i == j else 0.0 for j in range(ndof)] for i in range(ndof)]

    def axis_sizes(self) -> dict[str, int]:
        """The number of axes of each per-axis list and matrix given (checked against simulation.dof)."""
        return {f: len(getattr(self, f)) for f in _DEVICE_PER_AXIS + _DEVICE_MATRICES if getattr(self, f) is not None}


# --- operator ----------------------------------------------------------------------------------
class Sinusoid(Strict):
    kind: Literal["sinusoid"] = "sinusoid"
    amplitude_m: Length = 0.01
    frequency_hz: FreqHz = 0.5
    offset_m: Length = 0.0
    phase_rad: bounded(-1e6, 1e6, "rad") = 0.0


class Move(Strict):
    """One segment: go to `to_m` in `duration_s` (smooth min-jerk), or hold if `to_m` is omitted."""

    duration_s: bounded(0, TIME_MAX_S, "s", low_open=True)
    to_m: Length | None = None


class Moves(Strict):
    """A sequence of reach-hold-return segments, starting at x = 0."""

    kind: Literal["moves"] = "moves"
    segments: list[Move] = Field(min_length=1, max_length=100_000)


class CsvReference(Strict):
    """Reference from a CSV file with columns `t` [s] and `x` [m] (linear interpolation)."""

    kind: Literal["csv"] = "csv"
    path: FilePath


class Sinusoids(Strict):
    """n-DOF: one sinusoid per axis, x_ref_i = offset_i + amplitude_i sin(2 pi f_i t + phase_i)
    (each list has simulation.dof values; v_ref is its exact derivative)."""

    kind: Literal["sinusoids"] = "sinusoids"
    amplitude_m: PerAxis(Length)  # amplitude of each axis
    frequency_hz: PerAxis(FreqHz)  # frequency of each axis
    phase_rad: PerAxis(bounded(-1e6, 1e6, "rad")) | None = None  # phase of each axis at t = 0 (default 0)
    offset_m: PerAxis(Length) | None = None  # centre of each axis (default 0)

    @model_validator(mode="after")
    def _lengths(self):
        n = len(self.amplitude_m)
        for name in ("frequency_hz", "phase_rad", "offset_m"):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise ValueError(f"{name} has {len(v)} values, amplitude_m {n}")
        return self

    def axes(self) -> int:
        return len(self.amplitude_m)


class Waypoint(Strict):
    """Reach `to_m` in `move_s` along a straight line (minimum jerk), then hold it for `hold_s`."""

    to_m: PerAxis(Length)  # the waypoint, one coordinate per axis
    move_s: bounded(0, TIME_MAX_S, "s", low_open=True)  # duration of the move to it (zero velocity and acceleration at both ends)
    hold_s: bounded(0, TIME_MAX_S, "s") = 0.0  # time it is held after the move


class Waypoints(Strict):
    """n-DOF reach-hold-return moves: from `start_m` (default the origin) through the `points` in
    order, each a minimum-jerk straight line, x = a + (b - a) (10 s^3 - 15 s^4 + 6 s^5), s = t/move_s;
    after the last one the reference holds."""

    kind: Literal["waypoints"] = "waypoints"
    start_m: PerAxis(Length) | None = None  # where the reference starts (default the origin; the devices start at 0)
    points: Annotated[list[Waypoint], Field(min_length=1, max_length=100_000)]  # the waypoints, in order

    @model_validator(mode="after")
    def _lengths(self):
        n = self.axes()
        for i, w in enumerate(self.points):
            if len(w.to_m) != n:
                raise ValueError(f"points.{i}.to_m has {len(w.to_m)} coordinates, "
                                 f"{'start_m' if self.start_m is not None else 'points.0.to_m'} {n}")
        return self

    def axes(self) -> int:
        return len(self.start_m) if self.start_m is not None else len(self.points[0].to_m)


class CsvPath(Strict):
    """n-DOF reference from a CSV file with columns `t` [s] and `x0` ... `x{n-1}` [m], one per axis
    of simulation.dof (linear interpolation), and optionally `v0` ... `v{n-1}` [m/s] (else v_ref
    is the difference of x_ref, as for the 1-D references). Checked when the run is prepared."""

    kind: Literal["csv-path"] = "csv-path"
    path: FilePath  # CSV file with header t,x0,...[,v0,...] (t increasing); relative paths are relative to the scenario file

    def axes(self) -> None:
        return None  # the file's: read when the run is prepared


# References of one value per axis (the others are 1-D, moved along operator.direction).
PATH_REFERENCES = (Sinusoids, Waypoints, CsvPath)

Reference = Annotated[Union[Sinusoid, Moves, CsvReference, Sinusoids, Waypoints, CsvPath], Field(discriminator="kind")]


class ForceStep(Strict):
    """Scripted operator force: `force_N` applied from `start_s` to `stop_s`."""

    start_s: bounded(0, TIME_MAX_S, "s") = 0.0
    stop_s: bounded(0, TIME_MAX_S, "s", inf_ok=True) = math.inf
    force_N: bounded(-FORCE_MAX_N, FORCE_MAX_N, "N") = 0.0


class Multisine(Strict):
    """A known periodic force (blocks/operator.multisine_force): tones at k/period_s in [f_min_hz,
    f_max_hz], Schroeder phases, added to the scripted forces from start_s on. With kind = "force"
    the operator is then a known force source (what `passivelink transparency` identifies with)."""

    kind: Literal["multisine"] = "multisine"
    rms_N: bounded(0, FORCE_MAX_N, "N") = 0.1  # RMS of the summed tones
    f_min_hz: bounded(0, FREQ_MAX_HZ, "Hz", low_open=True) = 0.5  # lowest tone (rounded up to a multiple of 1/period_s)
    f_max_hz: bounded(0, FREQ_MAX_HZ, "Hz", low_open=True) = 50.0  # highest tone (below the Nyquist frequency 1/(2 dt_s))
    period_s: bounded(0, 1e4, "s", low_open=True) = 2.0  # period of the multisine; its tones are the multiples of 1/period_s
    start_s: bounded(0, TIME_MAX_S, "s") = 0.0  # the excitation is zero before this time

    @model_validator(mode="after")
    def _has_tones(self):
        _ordered(self, "f_min_hz", "f_max_hz")
        if math.floor(self.f_max_hz * self.period_s + 1e-9) < max(1, math.ceil(self.f_min_hz * self.period_s - 1e-9)):
            raise ValueError(f"no multiple of 1/period_s = {1 / self.period_s:g} Hz lies in [f_min_hz, f_max_hz]")
        return self


class Operator(Strict):
    """Human operator: a hand (PD spring-damper) tracking a reference, plus scripted forces."""

    kind: Literal["hand", "force"] = "hand"
    stiffness_N_per_m: Stiffness = 300.0
    damping_Ns_per_m: Damping = 2.0
    reference: Reference = Sinusoid()
    forces: list[ForceStep] = Field(default=[], max_length=10_000)
    # optional known force excitation, added to the scripted forces (none by default)
    excitation: Multisine | None = None
    # n-DOF: the direction (one component per axis, normalised here) along which a 1-D reference
    # (sinusoid, moves, csv) moves and the scripted forces and excitation push; default: the x axis.
    # A per-axis reference (sinusoids, waypoints, csv-path) gives every axis itself.
    direction: Annotated[list[bounded(-1e6, 1e6)], Field(min_length=1, max_length=MAX_DOF)] | None = None

    @model_validator(mode="after")
    def _direction(self):
        if self.direction is not None and math.fsum(c * c for c in self.direction) < 1e-12:
            raise ValueError("direction must not be the zero vector")
        return self

    def unit_direction(self, ndof: int) -> list[float]:
        """The operator's direction as a unit vector of ndof components."""
        if self.direction is None:
            return [1.0] + [0.0] * (ndof - 1)
        norm = math.sqrt(math.fsum(c * c for c in self.direction))
        return [c / norm for c in self.direction] if norm != 1.0 else [float(c) for c in self.direction]


# --- environment -------------------------------------------------------------------------------
Coordinate = Annotated[list[Length], Field(min_length=1, max_length=MAX_DOF)]


class Wall(Strict):
    """A unilateral planar wall. Along one axis (`axis`, 0 = x): at `position_m`, side +1 occupies
    x > position, -1 x < position. In n-DOF a wall of any orientation: `normal` (a unit vector into
    the wall, one component per axis, normalised here) and `point_m` (a point of its surface); it
    occupies normal . (x - point) > 0. An oblique normal couples the axes (blocks/environment.py)."""

    position_m: Length = 0.01
    side: Literal[1, -1] = 1
    axis: bounded(0, MAX_DOF - 1, kind=int) = 0  # the axis of position_m / side (ignored with normal)
    # n-DOF: a vector into the wall, one component per axis (normalised here); the wall is then the
    # plane through point_m with this normal, not position_m / side / axis
    normal: Annotated[list[bounded(-1e6, 1e6)], Field(min_length=1, max_length=MAX_DOF)] | None = None
    point_m: Coordinate | None = None  # with normal: a point of the surface (default: the origin)
    stiffness_N_per_m: Stiffness = 2000.0
    damping_Ns_per_m: Damping = 2.0
    model: Literal["kelvin-voigt", "hunt-crossley"] = "kelvin-voigt"
    exponent: bounded(0, 10, low_open=True) = 1.5  # Hunt-Crossley exponent n

    @model_validator(mode="after")
    def _geometry(self):
        if self.normal is None:
            if self.point_m is not None:
                raise ValueError("point_m needs a normal (without one the wall is position_m, side, axis)")
            return self
        if math.fsum(c * c for c in self.normal) < 1e-12:
            raise ValueError("normal must not be the zero vector")
        if self.point_m is not None and len(self.point_m) != len(self.normal):
            raise ValueError(f"point_m has {len(self.point_m)} components, normal {len(self.normal)}")
        return self

    def geometry(self, ndof: int) -> tuple[list[float], list[float]]:
        """(point [m], unit normal) of the wall in ndof axes."""
        if self.normal is None:
            point = [0.0] * ndof
            normal = [0.0] * ndof
            point[self.axis] = self.position_m
            normal[self.axis] = float(self.side)
            return point, normal
        norm = math.sqrt(math.fsum(c * c for c in self.normal))
        normal = [c / norm for c in self.normal] if norm != 1.0 else [float(c) for c in self.normal]
        point = [float(c) for c in self.point_m] if self.point_m is not None else [0.0] * len(self.normal)
        return point, normal


def _direction(v):
    """A 3-vector that can be normalized (environment.mujoco.axis)."""
    if math.hypot(*v) < 1e-3:
        raise ValueError("must be a direction (a nonzero 3-vector, normalized by the plant)")
    return v


class MujocoModel(Strict):
    """The slave's environment simulated by MuJoCo (environment.kind = "mujoco"; plants/mujoco.py).

    The slave axis is one joint of the model, or a tool site of an arm moving along `axis`
    (plants/mujoco_arm.py), or, in n-DOF, one slide joint per axis (`joints`,
    plants/mujoco_cartesian.py); the half sees what a rig reports: the axis positions and
    velocities (through the slave's encoder model) and a force sensor's reading.
    """

    # a shipped model's name (plants/models/<name>.xml, e.g. "slide-wall") or a path to an MJCF
    # file (*.xml, relative to the scenario file)
    model: str
    joint: str = "x"  # the slide joint of the slave axis
    # n-DOF: the slide joints of the slave's simulation.dof axes, in axis order (a Cartesian stage,
    # e.g. ["x", "y", "z"] of the shipped cartesian3-oblique); [] = `joint` is the one axis
    joints: Annotated[list[Annotated[str, Field(min_length=1, max_length=200)]], Field(max_length=MAX_DOF)] = []
    # a MuJoCo force sensor (at a site on the tool), projected on the joint axis; "" = the
    # constraint (contact) force on the joint
    force_sensor: str = "tool_ft"
    # physics steps per control period (the model's timestep becomes dt / this); 0 = simulation.physics_substeps
    physics_substeps: bounded(0, 1000, kind=int) = 0
    # a site on an arm's tool: the slave axis is its motion along `axis` (world frame), the arm driven
    # by task-space impedance (plants/mujoco_arm.py; `joint` is then unused); "" = `joint` is the axis
    site: str = Field("", max_length=200)
    # the world direction of the slave axis at `site` (a unit vector; normalized by the plant)
    axis: Annotated[list[bounded(-1, 1)], Field(min_length=3, max_length=3), AfterValidator(_direction)] = [1.0, 0.0, 0.0]

    @model_validator(mode="after")
    def _one_slave(self):
        if self.joints and self.site:
            raise ValueError("joints (a Cartesian stage's slide joints) and site (an arm's tool) name two different "
                             "slaves; give one")
        return self


class Obstacle(Strict):
    """A solid obstacle the slave's tool point cannot enter (n-DOF): a sphere (a disc in 2-DOF) or an
    axis-aligned box. At the slave's position it is the wall tangent to it there: a sphere's normal
    is radial, so its contact couples the axes as an oblique wall's does; a box's is the face the
    slave is least deep behind (blocks/environment.contact_frame). The contact law is a wall's."""

    shape: Literal["sphere", "box"] = "sphere"  # a sphere (center_m, radius_m) or an axis-aligned box (center_m, half_size_m)
    center_m: Coordinate  # its centre, one coordinate per axis
    radius_m: bounded(0, LENGTH_MAX_M, "m", low_open=True) | None = None  # sphere: its radius
    half_size_m: PerAxis(bounded(0, LENGTH_MAX_M, "m", low_open=True)) | None = None  # box: half its extent along each axis
    stiffness_N_per_m: Stiffness = 2000.0  # contact stiffness k (Hunt-Crossley: N/m^n)
    damping_Ns_per_m: Damping = 2.0  # contact damping c (Hunt-Crossley: multiplies d^n)
    model: Literal["kelvin-voigt", "hunt-crossley"] = "kelvin-voigt"  # the contact law, as a wall's
    exponent: bounded(0, 10, low_open=True) = 1.5  # Hunt-Crossley exponent n

    @model_validator(mode="after")
    def _size(self):
        if self.shape == "sphere" and (self.radius_m is None or self.half_size_m is not None):
            raise ValueError("a sphere needs radius_m (and no half_size_m)")
        if self.shape == "box":
            if self.half_size_m is None or self.radius_m is not None:
                raise ValueError("a box needs half_size_m (and no radius_m)")
            if len(self.half_size_m) != len(self.center_m):
                raise ValueError(f"half_size_m has {len(self.half_size_m)} values, center_m {len(self.center_m)}")
        return self


class Environment(Strict):
    # "walls": the analytic walls and obstacles below (blocks/environment.py); "mujoco": the MJCF model of `mujoco`
    kind: Literal["walls", "mujoco"] = "walls"
    walls: list[Wall] = Field(default=[], max_length=4)
    # n-DOF: spheres and axis-aligned boxes (at most 4 walls and obstacles together)
    obstacles: list[Obstacle] = Field(default=[], max_length=4)
    mujoco: MujocoModel | None = None

    @model_validator(mode="after")
    def _one_environment(self):
        if self.kind == "mujoco" and self.mujoco is None:
            raise ValueError("kind 'mujoco' needs an [environment.mujoco] table (model = ...)")
        if self.kind == "mujoco" and (self.walls or self.obstacles):
            raise ValueError("kind 'mujoco' takes its walls from the MJCF model; remove environment.walls and obstacles")
        if len(self.walls) + len(self.obstacles) > 4:
            raise ValueError(f"{len(self.walls)} walls and {len(self.obstacles)} obstacles: at most 4 together")
        if self.kind == "walls" and self.mujoco is not None:
            raise ValueError("[environment.mujoco] needs kind = 'mujoco'")
        return self


# --- channel -----------------------------------------------------------------------------------
class ConstantDelay(Strict):
    kind: Literal["constant"] = "constant"
    value_s: DelayS = 0.0


class SinusoidalDelay(Strict):
    kind: Literal["sinusoidal"] = "sinusoidal"
    mean_s: DelayS = 0.1
    amplitude_s: DelayS = 0.02
    frequency_hz: FreqHz = 0.5

    @model_validator(mode="after")
    def _nonneg(self):
        return _ordered(self, "amplitude_s", "mean_s")  # delay >= 0


class UniformDelay(Strict):
    kind: Literal["uniform"] = "uniform"
    low_s: DelayS = 0.05
    high_s: DelayS = 0.1

    @model_validator(mode="after")
    def _order(self):
        return _ordered(self, "low_s", "high_s")


class NormalDelay(Strict):
    """Normal distribution truncated to [low_s, high_s]."""

    kind: Literal["normal"] = "normal"
    mean_s: DelayS = 0.1
    std_s: DelayS = 0.02
    low_s: DelayS = 0.0
    high_s: DelayS = 1.0

    @model_validator(mode="after")
    def _order(self):
        return _ordered(self, "low_s", "high_s")


class ExponentialDelay(Strict):
    """shift_s + Exp(scale_s), truncated at max_s."""

    kind: Literal["exponential"] = "exponential"
    shift_s: DelayS = 0.05
    scale_s: bounded(0, DELAY_MAX_S, "s", low_open=True) = 0.02
    max_s: bounded(0, DELAY_MAX_S, "s", low_open=True) = 1.0

    @model_validator(mode="after")
    def _order(self):
        return _ordered(self, "shift_s", "max_s")


class TraceDelay(Strict):
    """Replay of recorded delays from CSV: column `delay_s`, optional `t` [s] (else one per packet)."""

    kind: Literal["trace"] = "trace"
    path: FilePath


Delay = Annotated[
    Union[ConstantDelay, SinusoidalDelay, UniformDelay, NormalDelay, ExponentialDelay, TraceDelay],
    Field(discriminator="kind"),
]


class NoLoss(Strict):
    kind: Literal["none"] = "none"


class BernoulliLoss(Strict):
    kind: Literal["bernoulli"] = "bernoulli"
    probability: Prob = 0.0


class GilbertElliottLoss(Strict):
    """Two-state burst loss: good <-> bad with per-packet transition probabilities."""

    kind: Literal["gilbert-elliott"] = "gilbert-elliott"
    p_good_to_bad: Prob = 0.01
    p_bad_to_good: Prob = 0.3
    loss_good: Prob = 0.0
    loss_bad: Prob = 1.0


Loss = Annotated[Union[NoLoss, BernoulliLoss, GilbertElliottLoss], Field(discriminator="kind")]


class Link(Strict):
    """One direction of the channel."""

    delay: Delay = ConstantDelay()
    loss: Loss = NoLoss()


class Channel(Strict):
    forward: Link = Link()  # master -> slave (T1)
    backward: Link = Link()  # slave -> master (T2)
    max_delay_s: bounded(0, DELAY_MAX_S, "s", low_open=True) = 2.0  # packets delayed beyond this are dropped (sizes the buffers)


# --- controller --------------------------------------------------------------------------------
class Gains(Strict):
    """Controller parameters of all architectures (each uses the ones it needs)."""

    coupling_stiffness_N_per_m: Stiffness = 250.0  # slave PD K for direct/wave/tdpa (Table I K_s)
    coupling_damping_Ns_per_m: Damping = 31.0  # slave PD B for direct/wave/tdpa (Table I, 0.031 N s/mm)
    k_pr_Ns_per_m: bounded(0, DAMP_MAX, "N s/m", low_open=True) = 32.0  # eq 25 K_pr (Table I, 0.032 N s/mm)
    lambda_per_s: bounded(0, 1e6, "1/s", low_open=True) = 2.0  # eq 21 lambda
    wave_impedance_Ns_per_m: bounded(0, DAMP_MAX, "N s/m", low_open=True) = 10.0  # b of the wave channel (rendered from sampled velocity)
    observer_impedance_Ns_per_m: bounded(0, DAMP_MAX, "N s/m", low_open=True) = 100.0  # b of the power observers, eq 27-28
    zeta_m2_per_s2: bounded(0, 1e6, "m^2/s^2", low_open=True) = 0.01  # eq 30: B_act = -P_m/zeta
    b_act_const_Ns_per_m: Damping = 0.0  # eq 30 constant branch
    b_act_max_Ns_per_m: Damping = 20.0  # largest damping the master actuator can render
    alpha_max_Ns_per_m: bounded(0, DAMP_MAX, "N s/m", inf_ok=True) = math.inf  # bound of the master PC gain; |alpha v| <= |f_m| anyway
    # power-pc's master impedance PC acts on the measured velocity v_m (the textbook PC) or on
    # r_m = v_m + lambda x_m (0.1.0's reading of Fig. 5, which adds a spring alpha lambda x_m)
    power_pc_port: Literal["velocity", "r"] = "velocity"
    # Under sampled rendering the master PC gain alpha is capped so that the master's total
    # damping B + alpha stays below this fraction of the device's zero-order-hold damping limit
    # (blocks/device.zoh_damping_limit): a digital rig cannot render more. 0.5 puts the pole of the
    # sampled velocity loop v' = (a - f (1 + a)) v at (a - 1)/2, near deadbeat (f = a/(1 + a)); at
    # 0.9 it sits at -0.81, a slowly decaying period-2 ring that the other loops can destabilise.
    alpha_zoh_fraction: bounded(0, 1) = 0.5
    tdot_filter_s: bounded(0, TIME_MAX_S, "s") = 0.05  # time constant of the delay-rate estimate
    # delay-rate estimator of the power observers (channel/receiver.py): the derivative of the
    # low-passed packet delay (unbiased), the first per-packet rate filter (biased), or Tdot = 0
    tdot_estimator: Literal["delay-derivative", "rate-filter", "zero"] = "delay-derivative"
    tdot_bound: bounded(0, 1, high_open=True) = 0.5  # |Tdot| bound
    # E_i of eq 1, credited to each TDPA observer at the start (the standard TDPA starts from 0).
    tdpa_initial_energy_J: bounded(0, 1e6, "J") = 0.0
    force_eps_N: bounded(0, 1, "N", low_open=True) = 1e-9  # PCs do not divide by |f| below this
    velocity_eps_m_per_s: bounded(0, 1, "m/s", low_open=True) = 1e-9  # PCs do not divide by |r| or |v| below this
    # The local virtual wall (controller virtual-wall): the master renders it itself, no channel.
    virtual_wall_stiffness_N_per_m: Stiffness = 1000.0  # virtual wall stiffness K
    virtual_wall_damping_Ns_per_m: bounded(-DAMP_MAX, DAMP_MAX, "N s/m") = 0.0  # virtual wall damping B (negative: active)
    virtual_wall_position_m: Length = 0.0  # surface; the wall occupies x > position
    # false: the spring-damper acts on both sides (a bilateral virtual coupling to the position)
    virtual_wall_unilateral: Flag = True


MAX_STEPS = 10_000_000
SEED_MAX = 2**63 - 1  # seeds are stored as int64 (traces, sweep results)
MAX_RING = 10_000_000  # packets buffered per direction (channel.max_delay_s / simulation.dt_s)
# Peak memory of one `passivelink run` (figure included): a fixed part (interpreter, Numba, pyarrow,
# matplotlib) plus a part per control period (the operator and channel inputs, the 36-column trace,
# its Parquet copy, the metrics' temporaries, the figure's lines). Fitted to the peak RSS of
# free-motion runs of 1, 2 and 10 M steps (1.38, 2.43, 9.87 GB; estimate 1.56, 2.49, 9.93 GB), with
# the base lowered by the 50 MiB that one OpenBLAS thread instead of two saves (cli/common.py; peaks
# re-measured 2026-12-17: 0.46, 0.93, 1.61 GiB at 0.3, 1, 2 M steps, figure drawn in the process or
# not; the estimate stays above them). tests/test_budgets.py re-measures a run against it.
RUN_BASE_BYTES = 550 * 2**20
RUN_BYTES_PER_STEP = 930


def run_memory_bytes(n_steps: int) -> int:
    """Estimated peak memory [bytes] of a run of n_steps control periods (see RUN_BYTES_PER_STEP)."""
    return RUN_BASE_BYTES + RUN_BYTES_PER_STEP * n_steps


def ring_size(max_delay_s: float, dt: float) -> int:
    """Packets stored in flight per direction: enough for the largest admitted delay."""
    return int(math.ceil(max_delay_s / dt)) + 2


class Simulation(Strict):
    # control period: 5 kHz, the rate at which Table I's gains (the defaults) render stably through
    # a zero-order hold on the Table I devices (docs/paper.md, "Table I under sampled control"); 1 kHz needs gains
    # below the devices' ZOH limit (21.6 N s/m for 10 g, 10 N s/m)
    dt_s: bounded(1e-9, 10, "s") = 0.0002
    duration_s: bounded(0, TIME_MAX_S, "s", low_open=True) = 10.0
    seed: bounded(0, SEED_MAX, kind=int) = 0
    position_bound_m: bounded(0, 1e6, "m", low_open=True) = 1.0  # |x| beyond this = diverged
    velocity_bound_m_per_s: bounded(0, 1e9, "m/s", low_open=True) = 50.0  # |v| beyond this = diverged
    # physics integration steps per control period (the command is held over the period): 2 at
    # the default rate integrates the plant at 10 kHz
    physics_substeps: bounded(1, 1000, kind=int) = 2
    # degrees of freedom of both devices: Cartesian axes x (, y (, z)); 1 is the paper's system
    dof: bounded(1, MAX_DOF, kind=int) = 1

    @field_validator("duration_s")
    @classmethod
    def _at_least_one_step(cls, v, info):
        dt = info.data.get("dt_s")
        if dt is None:
            return v
        n = round(v / dt)  # both bounded: at most 1e14, no overflow
        if n < 1:
            raise ValueError(f"must be at least one control period (dt_s = {dt:g} s)")
        if n > MAX_STEPS:
            raise ValueError(f"is {n:,} control periods of dt_s = {dt:g} s; at most {MAX_STEPS:,} allowed "
                             f"(a run of {n:,} periods would need about {run_memory_bytes(n) / 2**30:,.1f} GiB "
                             f"of memory)")
        return v


class Control(Strict):
    """How the actuators render the controllers' commands."""

    # "sampled" (the default): F = f0 - c v - k x is evaluated at the sampling instant from the
    # measured state and held over the period (zero-order hold), as a digital controller does.
    # "ideal-servo": F is rendered on the device's end-of-period state -- an idealisation, a
    # continuous servo inside the period, which hides sampled-data instability (docs/paper.md).
    rendering: Literal["sampled", "ideal-servo"] = "sampled"


class Passivity(Strict):
    """How the passivity observers and controllers of an n-DOF run act (docs/ndof.md)."""

    # "per-axis": one observer and PC per axis (each axis its own 1-DOF controller); "vector": one
    # per port, on the dot products over the axes, dissipating along the velocity or force
    # direction. The same for 1-DOF runs and for controllers without a PC (direct, wave, r-passivity).
    mode: Literal["per-axis", "vector"] = "per-axis"


class Metrics(Strict):
    contact_threshold_N: bounded(0, FORCE_MAX_N, "N", low_open=True) = 1e-3  # |f_e| above this counts as contact
    free_motion_guard_s: bounded(0, TIME_MAX_S, "s") = 0.3  # free motion = no contact within +- this
    energy_eps_J: bounded(0, 1e6, "J", low_open=True) = 1e-9  # tolerance of the energy passivity checks
    power_eps_W: bounded(0, 1e9, "W", low_open=True) = 1e-9  # tolerance of the power passivity checks
    # a felt-force step larger than this, reversed by the next step, counts as chatter
    chatter_threshold_N: bounded(0, FORCE_MAX_N, "N", low_open=True) = 0.01
    # cutoff of the one-pole high-pass of free_motion_feedback_hf_rms_N
    hf_cutoff_hz: bounded(0, FREQ_MAX_HZ, "Hz", low_open=True) = 50.0


# --- live nodes (live/) -----------------------------------------------------------------------------
def _per_axis_limit(unit: str):
    """One positive value for every axis, or a list of one per axis (1 to MAX_DOF; the Scenario
    checks it has simulation.dof of them). inf: no limit."""

    def check(v):
        vals = v if isinstance(v, list) else [v]
        if not 1 <= len(vals) <= MAX_DOF:
            raise ValueError(f"must be a number > 0 {unit} or a list of 1 to {MAX_DOF} of them (got {len(vals)} values)")
        for x in vals:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not (x > 0 and x <= 1e9 or x == math.inf):
                raise ValueError(f"must be a number in (0, 1e+09] {unit} or inf, or a list of one per axis")
        return [float(x) for x in v] if isinstance(v, list) else float(v)

    number = Annotated[float, Field(allow_inf_nan=True)]
    return Annotated[Union[number, list[number]], BeforeValidator(check)]


class LiveSafety(Strict):
    """The live nodes' limits (live/safety.py; docs/live.md, docs/ndof.md): per axis and as a norm.
    `passivelink node`/`live` options --force-limit etc. replace them."""

    force_limit_N: _per_axis_limit("N") = 50.0  # actuator force limit of each axis, on top of the devices' force_limit_N: one value in (0, 1e9] or inf for every axis, or a list of one per axis
    velocity_limit_m_per_s: _per_axis_limit("m/s") = 2.0  # brake while an axis's measured speed exceeds it: one value in (0, 1e9] or inf for every axis, or a list of one per axis
    force_norm_limit_N: bounded(0, 1e9, "N", low_open=True, inf_ok=True) = math.inf  # |F| above it: the force vector scaled to it, its direction kept
    velocity_norm_limit_m_per_s: bounded(0, 1e9, "m/s", low_open=True, inf_ok=True) = math.inf  # brake while |v| exceeds it


class Live(Strict):
    safety: LiveSafety = LiveSafety()  # the nodes' force and velocity limits, per axis and as a norm (docs/live.md)


# --- device drivers (a live node's plant; devices/) ------------------------------------------------
class Calibration(Strict):
    """One axis of a driver: device units -> SI. x = sign position_scale_m p + position_offset_m,
    v = sign position_scale_m p'; the device's force units = sign F / force_scale_N."""

    sign: Literal[1, -1] = 1  # -1: the device's positive direction is the scenario's -x
    position_scale_m: bounded(0, 1e6, "m", low_open=True) = 1.0  # metres per device position unit (e.g. a stage's pitch per turn)
    position_offset_m: float = 0.0  # x at device position 0
    force_scale_N: bounded(0, 1e6, "N", low_open=True) = 1.0  # newtons per device force unit (e.g. 2 pi / pitch per N m)


class DeviceDriver(Strict):
    """The device a live node drives on one side: a registered driver and its options."""

    # "sim": the built-in simulated device; else a driver name from `passivelink device list`
    # (entry point group passivelink.devices)
    driver: Annotated[str, Field(min_length=1, max_length=NAME_MAX, pattern=r"^[A-Za-z0-9_.:-]+$")] = "sim"
    # the driver's own options, validated by the driver (`passivelink device list` shows them)
    options: Annotated[dict[str, Union[bool, int, float, str]], Field(max_length=100)] = {}
    calibration: Calibration = Calibration()


class Devices(Strict):
    master: DeviceDriver = DeviceDriver()
    slave: DeviceDriver = DeviceDriver()


class Scenario(Strict):
    """A complete, reproducible teleoperation experiment."""

    name: Annotated[str, AfterValidator(_check_name)] = "custom"
    description: Annotated[str, Field(max_length=10_000)] = ""
    controller: Annotated[str, Field(min_length=1, max_length=128)] = "proposed"
    simulation: Simulation = Simulation()
    master: Device = Device()
    slave: Device = Device()
    operator: Operator = Operator()
    environment: Environment = Environment()
    channel: Channel = Channel()
    gains: Gains = Gains()
    control: Control = Control()  # how the actuators render the commands (sampled or ideal servo)
    passivity: Passivity = Passivity()  # n-DOF: per-axis or vector observers and passivity controllers
    metrics: Metrics = Metrics()
    devices: Devices = Devices()  # the live nodes' devices (ignored by the simulated engines)
    live: Live = Live()  # the live nodes' safety limits (ignored by the simulated engines)

    @model_validator(mode="after")
    def _excitation_below_nyquist(self):
        ex = self.operator.excitation
        if ex is not None and ex.f_max_hz >= 0.5 / self.simulation.dt_s:
            raise ValueError(f"operator.excitation.f_max_hz = {ex.f_max_hz:g} Hz must be below the Nyquist "
                             f"frequency 1/(2 dt_s) = {0.5 / self.simulation.dt_s:g} Hz")
        return self

    @model_validator(mode="after")
    def _axes(self):
        """Vectors given per axis have simulation.dof components; axes exist."""
        nd = self.simulation.dof
        if self.operator.direction is not None and len(self.operator.direction) != nd:
            raise ValueError(f"operator.direction has {len(self.operator.direction)} components; "
                             f"simulation.dof = {nd} needs {nd}")
        for i, w in enumerate(self.environment.walls):
            if w.normal is not None and len(w.normal) != nd:
                raise ValueError(f"environment.walls.{i}.normal has {len(w.normal)} components; "
                                 f"simulation.dof = {nd} needs {nd}")
            if w.normal is None and w.axis >= nd:
                raise ValueError(f"environment.walls.{i}.axis = {w.axis} must be below simulation.dof = {nd}")
        for key in ("force_limit_N", "velocity_limit_m_per_s"):
            v = getattr(self.live.safety, key)
            if isinstance(v, list) and len(v) not in (1, nd):
                raise ValueError(f"live.safety.{key} has {len(v)} values; simulation.dof = {nd} needs {nd} (or one "
                                 "value for every axis)")
        mj = self.environment.mujoco if self.environment.kind == "mujoco" else None
        if mj is not None and mj.joints and len(mj.joints) != nd:
            raise ValueError(f"environment.mujoco.joints has {len(mj.joints)} names; simulation.dof = {nd} needs {nd} "
                             f"(one slide joint per axis)")
        if mj is not None and nd > 1 and mj.site:
            raise ValueError(f"environment.mujoco.site: the arm slave drives one axis; simulation.dof = {nd} is not "
                             f"supported with it")
        if mj is not None and nd > 1 and not mj.joints:
            raise ValueError(f"environment.mujoco.joints: simulation.dof = {nd} needs {nd} slide joints of the model, "
                             f"one per axis (e.g. [\"x\", \"y\", \"z\"] of cartesian3-oblique); `joint` drives one axis")
        for i, ob in enumerate(self.environment.obstacles):
            if len(ob.center_m) != nd:
                raise ValueError(f"environment.obstacles.{i}.center_m has {len(ob.center_m)} coordinates; "
                                 f"simulation.dof = {nd} needs {nd}")
        for side in ("master", "slave"):
            for f, n in getattr(self, side).axis_sizes().items():
                if n != nd:
                    raise ValueError(f"{side}.{f} has {n} {'rows' if 'matrix' in f else 'values'}; "
                                     f"simulation.dof = {nd} needs {nd}")
        ref = self.operator.reference
        if isinstance(ref, PATH_REFERENCES):
            n = ref.axes()
            if n is not None and n != nd:
                raise ValueError(f"operator.reference ({ref.kind}) gives {n} axes; simulation.dof = {nd} needs {nd}")
        return self

    @model_validator(mode="after")
    def _buffers(self):
        """The channel's ring buffers hold max_delay_s / dt_s packets each; sized before allocation."""
        ring = ring_size(self.channel.max_delay_s, self.simulation.dt_s)
        if ring > MAX_RING:
            raise ValueError(
                f"channel.max_delay_s / simulation.dt_s = {self.channel.max_delay_s:g} s / {self.simulation.dt_s:g} s "
                f"buffers {ring:,} packets per direction; at most {MAX_RING:,} allowed (lower channel.max_delay_s)")
        return self

    @property
    def n_steps(self) -> int:
        """Control periods in the run: duration_s / dt_s, rounded."""
        return int(round(self.simulation.duration_s / self.simulation.dt_s))

    def with_(self, changes: Mapping[str, Any] | None = None, /, **fields: Any) -> Scenario:
        """A copy with some fields changed, validated as a scenario file is (`model_copy(update=...)`
        is not: it would accept a negative mass).

        `changes` maps dotted keys to values, as `--set` takes them (integers index lists):
        `sc.with_({"channel.forward.delay.value_s": 0.2, "environment.walls.0.stiffness_N_per_m": 5e3})`;
        keyword arguments spell the dots as double underscores:
        `sc.with_(channel__forward__delay__value_s=0.2)`. Values are Python values (a dict replaces a
        whole table, e.g. a delay model). Applied in order, `changes` first. Raises ScenarioError
        (a ValueError) naming the field and what is allowed.
        """
        data = self.model_dump(mode="python")
        for key, value in [*(changes or {}).items(), *((k.replace("__", "."), v) for k, v in fields.items())]:
            apply_override(data, key, value)
        try:
            return type(self).model_validate(data)
        except ValidationError as exc:
            raise ScenarioError(format_error(exc, type(self))) from None
