"""Z-width maps: the environments (K, B) a controller renders stably and passively at a delay.

Colgate & Brown (1994) call the range of virtual stiffness K and damping B a haptic device renders
stably (or passively) at a sampling period its Z-width. Here the question is asked of every
controller and delay: for a local controller (`virtual-wall`) (K, B) are its wall gains
`gains.virtual_wall_stiffness_N_per_m` / `_damping_Ns_per_m`; for a teleoperation controller they
are the slave-side wall `environment.walls[0]`. The channel gets a constant delay d each way.
Control is always sampled (`control.rendering = "sampled"`, a zero-order hold of the command
computed at the sample instant): on the ideal servo every wall is stable and the map is empty of
meaning.

How a run is judged (one run per (controller, delay, K, B), the scenario's excitation, seed and
duration):
- stable: the run did not diverge, i.e. the state stayed within `simulation.position_bound_m` /
  `velocity_bound_m_per_s` over `simulation.duration_s`. A finite horizon: an instability that
  grows by less than bound/response over the run is not seen, which biases the boundary up by
  an amount the tests bound (tests/test_maps.py).
- passive (port energy): stable, and the energy the operator has put into the master port never
  went below -metrics.energy_eps_J (metric operator_energy_min_J): nothing was returned to the
  operator that it did not put in. Seen only under a persistent excitation (a multisine,
  `operator.excitation`); a single push cannot reveal a non-passive wall.
- passive (observed energies): stable and no passivity violation of the controller's own
  observers (metric passivity_violations); null for controllers without observers.

The grid is run by the batch engine through the sweep runner (sweep/runner.run_sweep, local cores
or a Dask cluster: the same chunks, identical results). Then every column of the grid (fixed B)
where the verdict changes between neighbouring K is refined by bisection on K, all brackets of a
stage in one batch; a boundary point is the midpoint of its final bracket, +- half its width.
Refinement runs along K only: a boundary that is vertical in (B, K) is resolved to a grid cell.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..analysis.metrics import METRIC_NAMES
from ..controllers import get_controller
from ..scenario import config as cfg
from ..scenario.config import Scenario
from ..scenario.loader import ScenarioError
from ..sweep.grid import GridAxis
from ..sweep.runner import SweepPlan, run_sweep

CRITERIA = ("stable", "passive_port", "passive_observed")
M_DIV = METRIC_NAMES.index("diverged")
M_EOP = METRIC_NAMES.index("operator_energy_min_J")
M_VIOL = METRIC_NAMES.index("passivity_violations")
KEPT_METRICS = ("operator_energy_min_J", "passivity_violations", "min_energy_master_J", "min_energy_slave_J",
                "channel_energy_min_J", "diverged_at_s", "max_position_error_m", "contact_onsets")
M_ONSETS = METRIC_NAMES.index("contact_onsets")


class MapError(ScenarioError):
    """Bad map input (a ScenarioError: the CLI prints it as one line and exits with 2)."""


@dataclass(frozen=True)
class Axes:
    """What a map varies: the refined (vertical) quantity and the grid-column one.

    "environment": the wall stiffness K [N/m] (refined) and damping B [N s/m] (environment_keys);
    "device": the master device's viscosity b [N s/m] (refined) and mass m [kg], at the scenario's
    environment -- which devices render the scenario's wall stably (and passively)."""

    name: str
    y_label: str
    x_label: str
    y_column: str  # results.parquet column
    x_column: str
    y_option: str  # the CLI option that gives the values
    x_option: str


AXES = {
    "environment": Axes("environment", "environment stiffness K [N/m]", "environment damping B [N s/m]",
                        "K_N_per_m", "B_Ns_per_m", "--k", "--b"),
    "device": Axes("device", "master viscosity b [N s/m]", "master mass m [kg]",
                   "master_viscosity_Ns_per_m", "master_mass_kg", "--viscosity", "--mass"),
}


def environment_keys(controller: str) -> tuple[str, str]:
    """The scenario keys (K [N/m], B [N s/m]) a map varies for this controller."""
    if get_controller(controller).local:
        return "gains.virtual_wall_stiffness_N_per_m", "gains.virtual_wall_damping_Ns_per_m"
    return "environment.walls.0.stiffness_N_per_m", "environment.walls.0.damping_Ns_per_m"


def sampled(sc: Scenario) -> Scenario:
    """The scenario with sampled control (the maps' premise)."""
    return sc.model_copy(update={"control": sc.control.model_copy(update={"rendering": "sampled"})})


def with_delay(sc: Scenario, delay_s: float) -> Scenario:
    """The scenario with a constant delay each way (losses as the scenario has them)."""
    ch = sc.channel
    links = {side: getattr(ch, side).model_copy(update={"delay": cfg.ConstantDelay(value_s=delay_s)})
             for side in ("forward", "backward")}
    if delay_s > ch.max_delay_s:
        raise MapError(f"--delay {delay_s:g}: beyond channel.max_delay_s = {ch.max_delay_s:g} s (every packet would be lost)")
    return sc.model_copy(update={"channel": ch.model_copy(update=links)})


def with_environment(sc: Scenario, controller: str, k: float, b: float) -> Scenario:
    """The scenario with (K, B) set where this controller takes them (environment_keys).

    model_copy, not a new validation per point (thousands of points): the ranges were checked
    once by check_ranges."""
    if get_controller(controller).local:
        return sc.model_copy(update={"gains": sc.gains.model_copy(update={
            "virtual_wall_stiffness_N_per_m": float(k), "virtual_wall_damping_Ns_per_m": float(b)})})
    walls = list(sc.environment.walls)
    walls[0] = walls[0].model_copy(update={"stiffness_N_per_m": float(k), "damping_Ns_per_m": float(b)})
    return sc.model_copy(update={"environment": sc.environment.model_copy(update={"walls": walls})})


def with_point(sc: Scenario, controller: str, y: float, x: float, axes: str = "environment") -> Scenario:
    """The scenario at map point (y, x) of `axes` (Axes): the environment's (K, B), or the master
    device's (viscosity, mass)."""
    if axes == "device":
        return sc.model_copy(update={"master": sc.master.model_copy(update={
            "viscosity_Ns_per_m": float(y), "mass_kg": float(x)})})
    return with_environment(sc, controller, y, x)


def check_ranges(sc: Scenario, controllers, delays, k_values, b_values, axes: str = "environment") -> None:
    """One-line MapErrors for input the maps cannot run (before anything runs)."""
    if not controllers:
        raise MapError("--controller: give at least one")
    if len(set(controllers)) != len(controllers):
        raise MapError("--controller: a controller is repeated")
    for c in controllers:
        get_controller(c)  # UnknownController names the allowed ones
    if not delays:
        raise MapError("--delay: give at least one delay")
    for d in delays:
        if not (math.isfinite(d) and d >= 0):
            raise MapError(f"--delay {d!r}: must be a finite number of seconds >= 0")
    if axes not in AXES:
        raise MapError(f"axes {axes!r}: allowed are {', '.join(AXES)}")
    ax = AXES[axes]
    for name, vals in ((ax.y_option, k_values), (ax.x_option, b_values)):
        if len(vals) < 2:
            raise MapError(f"{name}: needs at least two values (a grid), got {len(vals)}")
        if any(not math.isfinite(v) for v in vals) or list(vals) != sorted(set(vals)):
            raise MapError(f"{name}: values must be finite, distinct and increasing")
    if axes == "device":
        if k_values[0] < 0:
            raise MapError(f"--viscosity: must be >= 0 N s/m, got {k_values[0]:g}")
        if b_values[0] <= 0:
            raise MapError(f"--mass: must be > 0 kg, got {b_values[0]:g}")
        if any(not get_controller(c).local for c in controllers) and not sc.environment.walls:
            raise MapError("environment.walls: the scenario has no wall for the device map to render")
        return
    if k_values[0] < 0:
        raise MapError(f"--k: stiffness must be >= 0 N/m, got {k_values[0]:g}")
    if any(not get_controller(c).local for c in controllers):
        if not sc.environment.walls:
            raise MapError("environment.walls: the scenario has no wall; a teleoperation map varies walls[0] "
                           "(add one, e.g. --set environment.walls.0.position_m=0.01)")
        if b_values[0] < 0:
            raise MapError(f"--b: a wall's damping must be >= 0 N s/m for teleoperation controllers, got {b_values[0]:g}")


@dataclass
class MapRuns:
    """Every run of a map, in the order they were run (grid first, then each refinement stage)."""

    stage: list[int] = field(default_factory=list)
    controller: list[str] = field(default_factory=list)
    delay_s: list[float] = field(default_factory=list)
    k: list[float] = field(default_factory=list)
    b: list[float] = field(default_factory=list)
    metrics: list[np.ndarray] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)

    def extend(self, stage, keys, res) -> None:
        for i, (c, d, k, b) in enumerate(keys):
            self.stage.append(stage)
            self.controller.append(c)
            self.delay_s.append(d)
            self.k.append(k)
            self.b.append(b)
            self.metrics.append(res.metrics[i])
            self.steps.append(int(res.rows[i]))


def verdicts(m: np.ndarray, energy_eps_J: float) -> dict[str, bool | None]:
    """stable / passive_port / passive_observed of one run's metric vector (see module doc);
    all None for a run that did not finish (an interrupted map: NaN metrics)."""
    if m[M_DIV] != m[M_DIV]:
        return {crit: None for crit in CRITERIA}
    stable = not m[M_DIV] > 0.5
    e_op = m[M_EOP]
    viol = m[M_VIOL]
    return {
        "stable": stable,
        "passive_port": bool(stable and e_op == e_op and e_op >= -energy_eps_J),
        "passive_observed": None if viol < 0 or viol != viol else bool(stable and viol == 0),
    }


@dataclass
class ZWidthMap:
    scenario: Scenario  # the base scenario (sampled control)
    controllers: list[str]
    delays_s: list[float]
    k_values: list[float]
    b_values: list[float]
    refine: int
    runs: MapRuns
    grid: dict  # (controller, delay) -> {criterion: bool/None array [len(b), len(k)]}
    # (controller, delay) -> {criterion: [{x: grid column (B or mass), y: boundary (K or viscosity),
    # y_lo, y_hi: its last bracket, below_is: the verdict below it}]}
    boundaries: dict
    wall_s: float
    stage_runs: list[int]
    interrupted: bool = False
    axes: str = "environment"  # AXES: what k_values (refined) and b_values (columns) are

    def max_stable_k(self, controller: str, delay_s: float, b: float = 0.0):
        """Largest K of the first stable stretch from the lowest K at damping b (a grid column), as
        (value [N/m], how): 'boundary' (refined), 'beyond-grid' (all stable: >= the last K) or
        'none' (the lowest K is already unstable). None if b is not a grid column or the map
        varies the device."""
        if self.axes != "environment" or b not in self.b_values:
            return None
        j = self.b_values.index(b)
        col = self.grid[(controller, delay_s)]["stable"][j]
        if any(v is None for v in col):  # an interrupted map: not every run of the column finished
            return None
        if not col[0]:
            return None, "none"
        first_bad = next((i for i, s in enumerate(col) if not s), None)
        if first_bad is None:
            return self.k_values[-1], "beyond-grid"
        for p in self.boundaries[(controller, delay_s)]["stable"]:
            if p["x"] == b and p["y_lo"] >= self.k_values[first_bad - 1] and p["y_hi"] <= self.k_values[first_bad]:
                return p["y"], "boundary"
        return 0.5 * (self.k_values[first_bad - 1] + self.k_values[first_bad]), "grid"


Progress = Callable[[str, int, int], None]  # (stage label, runs done in the stage, runs in the stage)


def _plan(points: list[Scenario], controllers: list[str], name: str) -> SweepPlan:
    """A sweep plan of explicit points (one run each, run i = point i with controller i)."""
    axes = [GridAxis(spec="point", keys=("point",), values=tuple(range(len(points))))]
    return SweepPlan(scenario=name, axes=axes, points=[((i,), sc) for i, sc in enumerate(points)],
                     controllers=sorted(set(controllers)), seeds=1,
                     runs=[(i, c, sc.simulation.seed) for i, (sc, c) in enumerate(zip(points, controllers))])


def _run_points(keys, bases, label, scheduler, workers, chunk_runs, progress, stop, axes):
    """Run (controller, delay, y, x) keys through the sweep runner; bases: (c, d) -> scenario."""
    pts = [with_point(bases[(c, d)], c, k, b, axes) for c, d, k, b in keys]
    plan = _plan(pts, [c for c, _, _, _ in keys], label)
    cb = (lambda done, steps: progress(label, done, plan.n_runs)) if progress else None
    if progress:
        progress(label, 0, plan.n_runs)
    return run_sweep(plan, scheduler=scheduler, workers=workers, chunk_runs=chunk_runs, progress=cb, stop=stop)


def zwidth_map(base: Scenario, controllers: list[str], delays_s: list[float], k_values: list[float],
               b_values: list[float], refine: int = 6, scheduler: str | None = None, workers: int | None = None,
               chunk_runs: int | None = None, progress: Progress | None = None, stop=None,
               axes: str = "environment") -> ZWidthMap:
    """The Z-width of every controller at every delay over the grid k_values x b_values, with
    `refine` bisection steps on K at every change of verdict along a grid column (module doc).
    axes = "device": k_values are master viscosities [N s/m], b_values master masses [kg] (Axes)."""
    if refine < 0:
        raise MapError(f"--refine {refine}: must be >= 0")
    k_values, b_values = [float(k) for k in k_values], [float(b) for b in b_values]
    delays_s = [float(d) for d in delays_s]
    check_ranges(base, controllers, delays_s, k_values, b_values, axes)
    base = sampled(base)
    eps = base.metrics.energy_eps_J
    bases = {(c, d): with_delay(base, d) for c in controllers for d in delays_s}
    t0 = time.perf_counter()
    runs = MapRuns()
    keys = [(c, d, k, b) for c in controllers for d in delays_s for b in b_values for k in k_values]
    res = _run_points(keys, bases, "grid", scheduler, workers, chunk_runs, progress, stop, axes)
    stage_runs = [len(keys)]
    runs.extend(0, keys, res)
    interrupted = res.interrupted
    nk, nb = len(k_values), len(b_values)
    grid = {}
    for ci, c in enumerate(controllers):
        for di, d in enumerate(delays_s):
            off = (ci * len(delays_s) + di) * nb * nk
            v = [verdicts(res.metrics[off + i], eps) for i in range(nb * nk)]
            grid[(c, d)] = {crit: [[v[j * nk + i][crit] for i in range(nk)] for j in range(nb)] for crit in CRITERIA}
    # brackets: (c, d, criterion, b, k_lo, k_hi, verdict at k_lo)
    brackets = []
    for (c, d), g in grid.items():
        for crit in CRITERIA:
            for j, b in enumerate(b_values):
                col = g[crit][j]
                for i in range(nk - 1):
                    if col[i] is not None and col[i] != col[i + 1]:
                        brackets.append([c, d, crit, b, k_values[i], k_values[i + 1], col[i]])
    for step in range(1, refine + 1):
        if not brackets or interrupted:
            break
        # one run per distinct midpoint: the three criteria of one run share it
        mids = list(dict.fromkeys((br[0], br[1], 0.5 * (br[4] + br[5]), br[3]) for br in brackets))
        res = _run_points(mids, bases, f"refine {step}/{refine}", scheduler, workers, chunk_runs, progress, stop,
                          axes)
        stage_runs.append(len(mids))
        runs.extend(step, mids, res)
        interrupted = res.interrupted
        verdict_at = {key: verdicts(res.metrics[i], eps) for i, key in enumerate(mids)}
        for br in brackets:
            mid = 0.5 * (br[4] + br[5])
            v = verdict_at[(br[0], br[1], mid, br[3])][br[2]]
            if v == br[6]:
                br[4] = mid
            else:
                br[5] = mid
    boundaries = {key: {crit: [] for crit in CRITERIA} for key in grid}
    for c, d, crit, b, lo, hi, low_ok in brackets:
        boundaries[(c, d)][crit].append({"x": b, "y": 0.5 * (lo + hi), "y_lo": lo, "y_hi": hi,
                                         "below_is": bool(low_ok)})
    for key in boundaries:
        for crit in CRITERIA:
            boundaries[key][crit].sort(key=lambda p: (p["x"], p["y"]))
    return ZWidthMap(scenario=base, controllers=list(controllers), delays_s=list(delays_s),
                     k_values=list(k_values), b_values=list(b_values), refine=refine, runs=runs, grid=grid,
                     boundaries=boundaries, wall_s=time.perf_counter() - t0, stage_runs=stage_runs,
                     interrupted=interrupted, axes=axes)


def runs_table(zmap: ZWidthMap):
    """The runs as a pyarrow table: stage, controller, delay_s, K_N_per_m, B_Ns_per_m (device maps:
    master_viscosity_Ns_per_m, master_mass_kg), steps, the
    verdicts, then the metrics that decide them (SI; null where a metric does not apply)."""
    import pyarrow as pa  # lazy: pyarrow only when writing

    r = zmap.runs
    m = np.array(r.metrics).reshape(len(r.stage), len(METRIC_NAMES))
    v = [verdicts(row, zmap.scenario.metrics.energy_eps_J) for row in m]
    cols = {
        "stage": pa.array(r.stage, pa.int64()),
        "controller": pa.array(r.controller),
        "delay_s": pa.array(r.delay_s, pa.float64()),
        AXES[zmap.axes].y_column: pa.array(r.k, pa.float64()),
        AXES[zmap.axes].x_column: pa.array(r.b, pa.float64()),
        "steps": pa.array(r.steps, pa.int64()),
    }
    for crit in CRITERIA:
        cols[crit] = pa.array([x[crit] for x in v], pa.bool_())
    for name in KEPT_METRICS:
        col = m[:, METRIC_NAMES.index(name)]
        if name == "passivity_violations":
            col = np.where(col < 0, np.nan, col)  # -1: the controller observes nothing
        cols[name] = pa.array(col, pa.float64(), from_pandas=True)
    return pa.table(cols)


def summary(zmap: ZWidthMap) -> dict:
    """JSON-ready: the grid, refinement, cost, and per controller and delay the boundary points and
    the largest K stable at B = 0 (when B = 0 is a grid column)."""
    out = {
        "scenario": zmap.scenario.name,
        "control_rate_hz": 1.0 / zmap.scenario.simulation.dt_s,
        "physics_substeps": zmap.scenario.simulation.physics_substeps,
        "rendering": zmap.scenario.control.rendering,
        "duration_s": zmap.scenario.simulation.duration_s,
        "axes": zmap.axes,
        "y_axis": AXES[zmap.axes].y_label,
        "x_axis": AXES[zmap.axes].x_label,
        "k_values_N_per_m" if zmap.axes == "environment" else "viscosity_values_Ns_per_m": zmap.k_values,
        "b_values_Ns_per_m" if zmap.axes == "environment" else "mass_values_kg": zmap.b_values,
        "delays_s": zmap.delays_s,
        "refine_steps": zmap.refine,
        "stage_runs": zmap.stage_runs,
        "runs": sum(zmap.stage_runs),
        "scenario_steps": int(sum(zmap.runs.steps)),
        "wall_s": zmap.wall_s,
        "machine": {"cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0]},  # how busy it was
        "interrupted": zmap.interrupted,
        "criteria": {"stable": "did not leave the position/velocity bounds over the run",
                     "passive_port": "stable and operator_energy_min_J >= -metrics.energy_eps_J",
                     "passive_observed": "stable and passivity_violations == 0 (null: the controller observes nothing)"},
        "controllers": {},
    }
    for c in zmap.controllers:
        keys = environment_keys(c) if zmap.axes == "environment" else ("master.viscosity_Ns_per_m", "master.mass_kg")
        per = {"y_key": keys[0], "x_key": keys[1], "delays": {}}
        for d in zmap.delays_s:
            g = zmap.grid[(c, d)]
            entry = {"boundaries": zmap.boundaries[(c, d)],
                     "grid_fraction": {crit: _fraction(g[crit]) for crit in CRITERIA},
                     "stable_but_contact_lost": _contact_lost(zmap, c, d)}
            ms = zmap.max_stable_k(c, d, 0.0)
            if ms is not None:
                entry["max_stable_K_at_B0_N_per_m"] = ms[0]
                entry["max_stable_K_at_B0_how"] = ms[1]
            per["delays"][f"{d:g}"] = entry
        out["controllers"][c] = per
    return out


def _contact_lost(zmap: ZWidthMap, controller: str, delay_s: float) -> float | None:
    """Share of the stable grid runs in which the slave lost and regained contact with the wall
    (contact_onsets > 1): bounded, but not rendering the wall steadily. None for local controllers
    (no slave-side wall) or when no grid run is stable."""
    if get_controller(controller).local:
        return None
    r = zmap.runs
    eps = zmap.scenario.metrics.energy_eps_J
    flags = [m[M_ONSETS] > 1 for st, c, d, m in zip(r.stage, r.controller, r.delay_s, r.metrics)
             if st == 0 and c == controller and d == delay_s and verdicts(m, eps)["stable"]]
    return None if not flags else sum(flags) / len(flags)


def _fraction(rows) -> float | None:
    flat = [x for row in rows for x in row if x is not None]
    return None if not flat else sum(flat) / len(flat)
