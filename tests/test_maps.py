"""Z-width and transparency maps against analytic oracles (maps/zwidth.py, maps/transparency.py).

Oracles:
- stability: the exact discrete-time closed loop of the sampled virtual wall on the sub-stepped
  device (blocks/device.sampled_wall_loop; derived in tests/test_virtual_wall.py), whose spectral
  radius crosses 1 at K*(B) (sampled_wall_gain_limit);
- passivity: Colgate & Schenkel (1997), passive iff b > K T/2 + |B| (blocks/device.zoh_passivity_margin)
  for the wall K + B (1 - z^-1)/T -- the backward-difference velocity of an encoder (here one of
  1e12 counts, unfiltered: quantization 8e-14 m), and at B = 0 whatever the velocity;
- wave variables at constant delay T: Z_d = Z_m + b (Z_e' + b tanh sT)/(b + Z_e' tanh sT)
  (maps/transparency.wave_displayed_impedance; Z_e' the slave's coupling in series with slave
  device and wall, Z_m the master device);
- direct coupling, zero delay, coupling stiffness 40x the wall's: Z_d -> Z_e at low frequency.
"""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.blocks.device import sampled_wall_gain_limit, sampled_wall_spectral_radius, zoh_passivity_margin
from passivelink.cli.main import main
from passivelink.maps.transparency import Excitation, result_summary, transparency
from passivelink.maps.zwidth import MapError, runs_table, zwidth_map
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import load_scenario

PULSE_S = 0.005


def wall_scenario(m, b, T, n, steps, *, excitation=None, encoder=False):
    """A bilateral sampled virtual wall on a (m, b) device: a 5 ms push, or a multisine force."""
    op = (cfg.Operator(kind="force", excitation=excitation) if excitation else
          cfg.Operator(kind="force", forces=[cfg.ForceStep(start_s=0.0, stop_s=PULSE_S, force_N=1.0)]))
    enc = cfg.Encoder(enabled=True, counts_per_rev=10**9, velocity_cutoff_hz=float("inf")) if encoder else cfg.Encoder()
    return cfg.Scenario(
        controller="virtual-wall",
        simulation=cfg.Simulation(dt_s=T, duration_s=steps * T, physics_substeps=n,
                                  position_bound_m=1.0, velocity_bound_m_per_s=1e3),
        master=cfg.Device(mass_kg=m, viscosity_Ns_per_m=b, encoder=enc),
        operator=op,
        gains=cfg.Gains(virtual_wall_unilateral=False),
    )


# (m [kg], b [N s/m], T [s], physics sub-steps); runs of 20,000 periods: an instability 5 % above K*
# grows by more than the 1 m bound / ~1 mm response within them (rho^20000 >> 1e3 for every case).
STABILITY_CASES = [
    (0.01, 10.0, 1e-3, 10),
    (0.05, 2.0, 5e-4, 2),
    (0.01, 0.5, 2e-3, 1),
]


@pytest.mark.parametrize("m,b,T,n", STABILITY_CASES)
def test_stability_boundary_is_the_exact_eigenvalue_boundary_within_one_cell(m, b, T, n):
    dampings = [0.0, 0.5 * b]
    k_star0 = sampled_wall_gain_limit(m, b, T, n, damping=0.0)
    k_values = list(np.linspace(0.0, 2.0 * k_star0, 17))
    cell = k_values[1] - k_values[0]
    zmap = zwidth_map(wall_scenario(m, b, T, n, 20000), ["virtual-wall"], [0.0], k_values, dampings, refine=6)
    grid = zmap.grid[("virtual-wall", 0.0)]["stable"]
    for j, B in enumerate(dampings):
        k_star = sampled_wall_gain_limit(m, b, T, n, damping=B)
        assert k_star < k_values[-1]
        pts = [p for p in zmap.boundaries[("virtual-wall", 0.0)]["stable"] if p["x"] == B]
        assert len(pts) == 1 and pts[0]["below_is"]  # one boundary: stable below, unstable above
        assert abs(pts[0]["y"] - k_star) < cell, (B, pts[0]["y"], k_star, cell)
        # after 6 bisections the bracket is 1/64 of a cell; the finite horizon biases it up, never down
        assert pts[0]["y_hi"] - pts[0]["y_lo"] == pytest.approx(cell / 64)
        assert pts[0]["y_hi"] > k_star
        # every grid verdict agrees with the eigenvalues, but in the cell just above K*
        for i, K in enumerate(k_values):
            exact = sampled_wall_spectral_radius(m, b, T, n, K, B) < 1.0
            if not (k_star < K < k_star + cell):
                assert grid[j][i] == exact, (B, K)
    assert zmap.max_stable_k("virtual-wall", 0.0, 0.0)[1] == "boundary"


def test_passive_region_is_colgate_schenkel_where_that_bound_is_exact():
    """Backward-difference velocity (encoder), B <= 0: passive iff b > K T/2 + |B|. The passive
    region is found by the port energy under a multisine force and lies inside the stable one."""
    m, b, T, n = 0.01, 10.0, 1e-3, 10
    ex = cfg.Multisine(rms_N=0.1, f_min_hz=1.0, f_max_hz=50.0, period_s=1.0)
    k_values = list(np.linspace(0.0, 30000.0, 21))
    cell = k_values[1] - k_values[0]
    dampings = [-2.0, 0.0]
    zmap = zwidth_map(wall_scenario(m, b, T, n, 4000, excitation=ex, encoder=True), ["virtual-wall"], [0.0],
                      k_values, dampings, refine=5)
    key = ("virtual-wall", 0.0)
    for j, B in enumerate(dampings):
        k_pass = 2.0 * (b - abs(B)) / T  # zoh_passivity_margin = 0
        assert zoh_passivity_margin(b, k_pass, B, T) == pytest.approx(0.0, abs=1e-12)
        pts = [p for p in zmap.boundaries[key]["passive_port"] if p["x"] == B]
        assert len(pts) == 1 and pts[0]["below_is"]
        assert abs(pts[0]["y"] - k_pass) < cell, (B, pts[0]["y"], k_pass)
        passive, stable = zmap.grid[key]["passive_port"][j], zmap.grid[key]["stable"][j]
        assert all(s for p, s in zip(passive, stable) if p)  # passive => stable
        assert any(s and not p for p, s in zip(passive, stable))  # stable but not passive exists
    assert all(v is None for row in zmap.grid[key]["passive_observed"] for v in row)  # no observers


def test_maps_are_deterministic_and_the_table_lists_every_run(tmp_path):
    sc = wall_scenario(0.01, 10.0, 1e-3, 1, 2000)
    args = (["virtual-wall"], [0.0], [0.0, 30000.0, 60000.0, 90000.0], [0.0, 5.0])
    a = zwidth_map(sc, *args, refine=3, chunk_runs=3)
    b = zwidth_map(sc, *args, refine=3, workers=1)
    assert a.boundaries == b.boundaries and a.grid == b.grid
    ta, tb = runs_table(a), runs_table(b)
    assert ta.equals(tb) and ta.num_rows == sum(a.stage_runs) and a.stage_runs[0] == 8
    assert set(ta.column("stage").to_pylist()) == {0, 1, 2, 3}


def test_bad_map_input_is_a_map_error():
    sc = load_scenario("free-motion")
    with pytest.raises(MapError, match="environment.walls"):
        zwidth_map(sc, ["direct"], [0.0], [0.0, 1.0], [0.0, 1.0])
    sc = load_scenario("wall-contact")
    with pytest.raises(MapError, match="--b"):
        zwidth_map(sc, ["direct"], [0.0], [0.0, 1.0], [-1.0, 1.0])
    with pytest.raises(MapError, match="--k"):
        zwidth_map(sc, ["direct"], [0.0], [1.0], [0.0, 1.0])
    with pytest.raises(MapError, match="--delay"):
        zwidth_map(sc, ["direct"], [-0.1], [0.0, 1.0], [0.0, 1.0])


def _identify(controllers, delays, sets, ex):
    sc = load_scenario("wall-contact", ["simulation.dt_s=0.0002", *sets])
    results, _ = transparency(sc, controllers, delays, ex)
    return results


EX = Excitation(preload_N=1.0, rms_N=0.1, f_min_hz=0.5, f_max_hz=50.0, period_s=2.0, settle_s=1.0, periods=3)


def test_wave_displayed_impedance_is_the_constant_delay_formula():
    """Tolerance: over the tones with coherence > 0.95, median 3 % and max 8 % (measured: 1.5 % and
    5.2 % at 50 ms): the formula is continuous-time, the engine samples at 5 kHz with a ZOH."""
    (r,) = _identify(["wave"], [0.05], ["environment.walls.0.stiffness_N_per_m=500"], EX)
    assert not r.diverged and r.contact_lost_rows == 0
    good = r.good
    assert good.sum() >= 0.9 * good.size
    err = np.abs(r.z_d[good] - r.z_analytic[good]) / np.abs(r.z_analytic[good])
    assert np.median(err) < 0.03 and np.max(err) < 0.08, (np.median(err), np.max(err))
    # the formula is not trivially met: the environment alone is far off
    assert np.median(np.abs(r.z_d[good] - r.z_e[good]) / np.abs(r.z_e[good])) > 1.0


def test_direct_stiff_coupling_at_zero_delay_displays_the_environment_at_low_frequency():
    """Z_d -> Z_e as the coupling stiffens and the frequency falls: the displayed stiffness is the
    wall in series with the coupling, K_e K_c/(K_e + K_c), within 0.1 % (measured 1e-10), so it
    converges to K_e as K_c grows; at 0.25 Hz |Z_d - Z_e|/|Z_e| < 10 % (what is left is the
    devices' viscosity, 2 x 10 N s/m, which the operator feels on top of the wall: B_d = 20 N s/m)."""
    k_e = 2000.0
    ex = Excitation(preload_N=1.0, rms_N=0.1, f_min_hz=0.25, f_max_hz=20.0, period_s=4.0, settle_s=1.0, periods=3)
    gaps = []
    for k_c in (20000.0, 40000.0):
        (r,) = _identify(["direct"], [0.0], [f"environment.walls.0.stiffness_N_per_m={k_e}",
                                             f"gains.coupling_stiffness_N_per_m={k_c}"], ex)
        s = result_summary(r, (0.25, 1.0), 1.0)
        assert not r.diverged and r.contact_lost_rows == 0 and s["coherent_tones"] == 4
        assert s["analytic_error"]["max"] < 0.01  # Z_m + e^{-2sT} Z_e' (measured 0.06 %)
        k_d = s["displayed"]["stiffness_N_per_m"]
        assert k_d == pytest.approx(k_e * k_c / (k_e + k_c), rel=1e-3)
        gaps.append(k_e - k_d)
        lowest = r.good & (r.freq_hz == 0.25)
        err = np.abs(r.z_d[lowest] - r.z_e[lowest]) / np.abs(r.z_e[lowest])
    assert gaps[1] < 0.6 * gaps[0]  # twice the coupling stiffness, about half the stiffness deficit
    assert err[0] < 0.10


def test_cli_zwidth_and_transparency_write_their_files(tmp_path):
    out = tmp_path / "zw"
    with pytest.raises(SystemExit) as exc:
        main(["zwidth", "virtual-wall", "-c", "virtual-wall", "--k", "0:60000:30000", "--b", "0,5", "--refine", "2",
              "--set", "simulation.duration_s=0.5", "--out", str(out)])
    assert exc.value.code == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["schema_version"] >= 1 and doc["rendering"] == "sampled" and doc["refine_steps"] == 2
    assert pq.read_table(out / "results.parquet").num_rows == doc["runs"]
    assert (out / "zwidth.png").stat().st_size > 0
    out = tmp_path / "tr"
    with pytest.raises(SystemExit) as exc:
        main(["transparency", "wall-contact", "-c", "wave", "--band", "1:20", "--period", "1", "--periods", "2",
              "--settle", "0.5", "--out", str(out)])
    assert exc.value.code == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["results"][0]["controller"] == "wave" and (out / "bode-wave.png").stat().st_size > 0


@pytest.mark.parametrize("args,needle", [
    (["zwidth", "free-motion", "-c", "direct"], "environment.walls"),
    (["zwidth", "wall-contact", "--k", "5"], "--k"),
    (["zwidth", "wall-contact", "--delay", "a"], "--delay"),
    (["zwidth", "wall-contact", "--refine", "-1"], "--refine"),
    (["zwidth", "wall-contact", "--device", "--k", "1,2"], "--device"),
    (["zwidth", "wall-contact", "--mass", "1,2"], "--device"),
    (["zwidth", "wall-contact", "--device", "--mass", "0,1"], "--mass"),
    (["transparency", "wall-contact", "--band", "10:1"], "--band"),
    (["transparency", "wall-contact", "--band", "1:3000"], "Nyquist"),  # 5 kHz: Nyquist 2.5 kHz
    (["transparency", "wall-contact", "-c", "nope"], "nope"),
])
def test_cli_bad_input_is_one_line_exit_2(args, needle, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_dask_map_equals_the_local_map():
    distributed = pytest.importorskip("distributed")
    sc = load_scenario("contact-probe", ["simulation.duration_s=0.6"])
    args = (["direct", "wave"], [0.0, 0.05], [0.0, 5000.0, 50000.0], [0.0, 10.0])
    local = zwidth_map(sc, *args, refine=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  scheduler_port=0, dashboard_address=":0") as cluster:
        remote = zwidth_map(sc, *args, refine=2, scheduler=cluster.scheduler_address, chunk_runs=5)
        ex = Excitation(settle_s=0.5, period_s=1.0, periods=2, f_min_hz=1.0, f_max_hz=20.0)
        tr_local, _ = transparency(sc, ["wave", "proposed"], [0.05], ex)
        tr_remote, _ = transparency(sc, ["wave", "proposed"], [0.05], ex, scheduler=cluster.scheduler_address)
    assert runs_table(local).equals(runs_table(remote))
    assert local.boundaries == remote.boundaries and local.grid == remote.grid
    for a, b in zip(tr_local, tr_remote, strict=True):
        assert (a.controller, a.delay_s) == (b.controller, b.delay_s)
        assert np.array_equal(a.z_d, b.z_d, equal_nan=True) and np.array_equal(a.coherence, b.coherence)


@pytest.mark.parametrize("K,B", [(20000.0, 0.0), (5000.0, -2.0)])
def test_sampled_virtual_wall_displays_the_zoh_negative_damping(K, B):
    """The wall rendered through a zero-order hold feels like K and b + B - K T/2 at low frequency:
    the ZOH's half-period lag turns the spring into a negative damping K T/2 (the origin of Colgate
    & Schenkel's bound). Identified K_d to 1e-6, B_d to 0.1 % (measured 1e-5), M_d = m to 10 %."""
    m, b, T = 0.01, 10.0, 2e-4
    sc = load_scenario("contact-probe", [f"gains.virtual_wall_stiffness_N_per_m={K}",
                                         f"gains.virtual_wall_damping_Ns_per_m={B}"])
    (r,), _ = transparency(sc, ["virtual-wall"], [0.0], Excitation(settle_s=1.0, periods=3))
    d = result_summary(r, (0.5, 50.0), 5.0)["displayed"]
    assert d["stiffness_N_per_m"] == pytest.approx(K, rel=1e-6)
    assert d["damping_Ns_per_m"] == pytest.approx(b + B - K * T / 2, rel=1e-3)
    assert d["mass_kg"] == pytest.approx(m, rel=0.1)


def _doc_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "make_maps_doc.py"
    spec = importlib.util.spec_from_file_location("make_maps_doc", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_transparency_doc_is_rendered_from_the_committed_maps():
    """docs/transparency.md and the map-cost section of docs/benchmarks.md are what
    scripts/make_maps_doc.py renders from docs/maps/*.json; the maps cover every controller at
    0/50/100/200 ms on sampled control, and every figure the page shows exists."""
    import re

    from passivelink.controllers import controller_names

    mod = _doc_script()
    z, t = mod.load()
    doc, bench = mod.render_all(z, t)
    assert mod.DOC.read_text() == doc, "run: .venv/bin/python scripts/make_maps_doc.py --render"
    assert mod.BENCH.read_text() == bench, "run: .venv/bin/python scripts/make_maps_doc.py --render"
    assert mod.BENCH.read_text().rstrip().endswith(mod.BENCH_END)  # the section closes the file
    delays = [0.0, 0.05, 0.1, 0.2]
    assert z["rendering"] == "sampled" and z["delays_s"] == delays and set(z["controllers"]) == set(controller_names())
    assert {(r["controller"], r["delay_s"]) for r in t["results"]} == {(c, d) for c in controller_names() for d in delays}
    figures = re.findall(r"\]\((figures/[^)]+\.png)\)", mod.DOC.read_text())
    assert len(figures) == 1 + len(controller_names())
    for f in figures:
        assert (mod.DOC.parent / f).stat().st_size > 0, f


def test_what_the_transparency_doc_says_holds_for_the_committed_maps():
    """Each statement of docs/transparency.md's "What the maps say", against docs/maps/*.json."""
    from passivelink.controllers import get_controller

    z, t = _doc_script().load()
    delays = ["0", "0.05", "0.1", "0.2"]

    def entry(c, d):
        return z["controllers"][c]["delays"][d]

    def kmax(c, d):
        e = entry(c, d)
        return e["max_stable_K_at_B0_N_per_m"], e["max_stable_K_at_B0_how"]

    def frac(c, d, crit="stable"):
        return entry(c, d)["grid_fraction"][crit]

    for c in ("direct", "r-passivity"):
        assert kmax(c, "0")[1] == "beyond-grid" and kmax(c, "0")[0] == 500000
        assert 100 < kmax(c, "0.05")[0] < 1000 and kmax(c, "0.1")[0] < kmax(c, "0.05")[0]
        assert kmax(c, "0.2")[1] == "none"
    for c in ("wave", "tdpa", "power-pc", "proposed"):
        assert all(frac(c, d) == 1.0 for d in delays)
    for c in ("tdpa", "proposed"):
        assert all(entry(c, d)["stable_but_contact_lost"] > 0.5 for d in delays[1:])
    for c in ("wave", "tdpa", "power-pc"):
        assert all(frac(c, d, "passive_port") == frac(c, d) for d in delays)
    assert 0.25 < frac("proposed", "0.2", "passive_port") < 0.4
    assert all(1000 < p["y"] < 2000 for p in entry("proposed", "0.2")["boundaries"]["passive_port"])
    for c in ("r-passivity", "proposed"):
        assert all(frac(c, d, "passive_observed") == 0.0 for d in delays)
    vw = {kmax("virtual-wall", d)[0] for d in delays}
    exact = sampled_wall_gain_limit(0.01, 10.0, 2e-4, z["physics_substeps"], damping=0.0)
    assert len(vw) == 1 and abs(vw.pop() - exact) < 6250 and z["physics_substeps"] == 4
    res = {(r["controller"], r["delay_s"]): r for r in t["results"]}
    kd = [res[("wave", d)]["displayed"]["stiffness_N_per_m"] for d in (0.0, 0.05, 0.1, 0.2)]
    assert kd == sorted(kd, reverse=True) and 200 < kd[0] < 240 and kd[-1] < 30
    assert all(res[("wave", d)]["analytic_error"]["median"] < 0.015 for d in (0.0, 0.05, 0.1, 0.2))
    assert all(45 < res[("power-pc", d)]["displayed"]["damping_Ns_per_m"] < 90 for d in (0.0, 0.05, 0.1, 0.2))
    for c in ("direct", "r-passivity"):
        assert all(res[(c, d)]["diverged"] for d in (0.05, 0.1, 0.2))
    assert all(res[("proposed", d)]["displayed"]["stiffness_N_per_m"] is None for d in (0.05, 0.1, 0.2))
    assert res[("tdpa", 0.2)]["displayed"]["stiffness_N_per_m"] is None
    teleop = [r for r in t["results"] if not get_controller(r["controller"]).local]
    assert all(r["displayed"]["stiffness_N_per_m"] <= 230 for r in teleop if r["displayed"]["stiffness_N_per_m"])


@settings(max_examples=40, deadline=None)
@given(rms=st.floats(0.01, 10.0), period=st.sampled_from([0.5, 1.0, 2.0, 4.0]),
       f_lo=st.floats(0.1, 20.0), span=st.floats(0.0, 100.0), start=st.floats(0.0, 1.0))
def test_multisine_has_its_rms_and_period_and_is_zero_before_start(rms, period, f_lo, span, start):
    """Over one whole period, sampled 4x faster than its highest tone, the tones are orthogonal:
    the RMS is exactly rms_N (to rounding); the signal repeats with the period; nothing before start."""
    from passivelink.blocks.operator import multisine_force, multisine_tones

    f_hi = f_lo + span
    if not multisine_tones(f_lo, f_hi, period):
        return
    n = 4 * max(multisine_tones(f_lo, f_hi, period)) + 4
    t = start + np.arange(n) * (period / n)
    f = multisine_force(t, rms, f_lo, f_hi, period, start)
    assert np.sqrt(np.mean(f * f)) == pytest.approx(rms, rel=1e-9)
    assert np.allclose(multisine_force(t + period, rms, f_lo, f_hi, period, start), f, atol=1e-9 * rms)
    assert not np.any(multisine_force(start - 0.01 - t[:5] + t[0], rms, f_lo, f_hi, period, start))


def test_device_map_finds_the_viscosity_a_wall_needs_from_the_eigenvalues():
    """--device: at a fixed virtual wall (30 kN/m, B = 0, 1 kHz, 10 sub-steps) the master's
    viscosity must exceed b*(m) for stability, b* from the spectral radius of the exact loop;
    the refined boundary is within one grid cell (2 N s/m) of it (measured 0.1-0.25 N s/m)."""
    T, n, K = 1e-3, 10, 30000.0

    def b_star(m):
        lo, hi = 0.0, 40.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if sampled_wall_spectral_radius(m, mid, T, n, K, 0.0) < 1.0 else (mid, hi)
        return 0.5 * (lo + hi)

    sc = wall_scenario(0.01, 10.0, T, n, 4000).model_copy(
        update={"gains": cfg.Gains(virtual_wall_stiffness_N_per_m=K, virtual_wall_unilateral=False)})
    masses = [0.01, 0.05]
    zmap = zwidth_map(sc, ["virtual-wall"], [0.0], list(np.arange(0.0, 21.0, 2.0)), masses, refine=3, axes="device")
    pts = zmap.boundaries[("virtual-wall", 0.0)]["stable"]
    assert [p["x"] for p in pts] == masses and not any(p["below_is"] for p in pts)  # unstable below
    for p in pts:
        assert abs(p["y"] - b_star(p["x"])) < 2.0, (p, b_star(p["x"]))
    assert runs_table(zmap).column_names[3:5] == ["master_viscosity_Ns_per_m", "master_mass_kg"]
    assert zmap.max_stable_k("virtual-wall", 0.0, 0.0) is None


def test_an_interrupted_map_judges_only_the_runs_that_finished():
    import threading

    stop = threading.Event()
    stop.set()  # checked between chunks: the first chunk runs, the rest do not
    sc = wall_scenario(0.01, 10.0, 1e-3, 1, 500)
    zmap = zwidth_map(sc, ["virtual-wall"], [0.0], [0.0, 1e4, 2e4, 3e4, 4e4, 5e4], [0.0, 5.0], chunk_runs=2, stop=stop)
    flat = [v for row in zmap.grid[("virtual-wall", 0.0)]["stable"] for v in row]
    assert zmap.interrupted and flat[:2] == [True, True] and all(v is None for v in flat[2:])
    assert zmap.stage_runs == [12]  # no refinement after an interrupt
    assert zmap.max_stable_k("virtual-wall", 0.0, 0.0) is None


def test_cli_json_prints_the_summary_on_stdout(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["zwidth", "virtual-wall", "-c", "virtual-wall", "--k", "0,60000", "--b", "0,5", "--refine", "1",
              "--set", "simulation.duration_s=0.2", "--no-plots", "--json", "--out", str(tmp_path)])
    assert exc.value.code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == json.loads((tmp_path / "summary.json").read_text()) and not (tmp_path / "zwidth.png").exists()
