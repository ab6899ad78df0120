"""The Python API (`import passivelink as pl`, passivelink/api): loading and changing scenarios with
validation, runs, metrics, tables, DataFrames, plots; what importing it costs and leaves alone."""

from __future__ import annotations

import inspect
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import passivelink as pl
from passivelink import api
from passivelink.analysis.metrics import METRIC_NAMES, metrics
from passivelink.core import layout as L
from passivelink.scenario.loader import ScenarioError, builtin_names, from_toml, load_scenario

ROOT = Path(__file__).resolve().parent.parent


def _py(code: str, **env) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter with this tree first on the path."""
    e = {**os.environ, "PYTHONPATH": str(ROOT / "src"), **env}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=300)


@pytest.fixture(scope="module")
def short():
    return pl.scenario("wall-contact", simulation__duration_s=2.0)


@pytest.fixture(scope="module")
def run(short):
    return pl.simulate(short, "proposed")


# --- scenarios -----------------------------------------------------------------------------------
def test_scenario_by_name_is_the_loaded_built_in():
    assert pl.scenario("wall-contact") == load_scenario("wall-contact")
    assert pl.scenarios() == builtin_names()


def test_scenario_from_a_toml_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\ncontroller = "tdpa"\n[simulation]\nduration_s = 1.5\n')
    sc = pl.scenario(path)
    assert (sc.name, sc.controller, sc.simulation.duration_s) == ("mine", "tdpa", 1.5)
    assert pl.scenario(str(path), "simulation.duration_s=0.5").simulation.duration_s == 0.5


def test_with_keywords_dicts_and_set_strings_agree():
    sc = pl.scenario("wall-contact")
    by_kw = sc.with_(channel__forward__delay__value_s=0.2, environment__walls__0__stiffness_N_per_m=5000.0)
    by_dict = sc.with_({"channel.forward.delay.value_s": 0.2, "environment.walls.0.stiffness_N_per_m": 5000.0})
    by_set = load_scenario("wall-contact", ["channel.forward.delay.value_s=0.2",
                                            "environment.walls.0.stiffness_N_per_m=5000"])
    assert by_kw == by_dict == by_set
    assert by_kw.channel.forward.delay.value_s == 0.2 and sc.channel.forward.delay.value_s != 0.2  # a copy
    # a dict replaces a whole table (here: the delay model)
    uni = sc.with_({"channel.forward.delay": {"kind": "uniform", "low_s": 0.05, "high_s": 0.1}})
    assert (uni.channel.forward.delay.kind, uni.channel.forward.delay.high_s) == ("uniform", 0.1)


@pytest.mark.parametrize("name", builtin_names())
def test_with_nothing_changed_is_the_same_scenario(name):
    sc = load_scenario(name)
    assert sc.with_() == sc


@pytest.mark.parametrize("change, field, allowed", [
    ({"master__mass_kg": -0.01}, "master.mass_kg", "must be in [1e-09, 1e+06] kg"),
    ({"simulation__dt_s": 0.0}, "simulation.dt_s", "must be in [1e-09, 10] s"),
    ({"channel__forward__loss": {"kind": "bernoulli", "probability": 1.5}}, "channel.forward.loss.probability",
     "must be in [0, 1]"),
    ({"simulation__bogus": 1}, "simulation.bogus", "unknown key; allowed: dt_s"),
])
def test_with_validates_like_a_scenario_file(change, field, allowed):
    sc = pl.scenario("wall-contact")
    # the trap the API avoids: model_copy(update=...) accepts a negative mass without a word
    assert sc.model_copy(update={"master": sc.master.model_copy(update={"mass_kg": -1.0})}).master.mass_kg == -1.0
    with pytest.raises(ValueError) as exc:
        sc.with_(**change)
    assert isinstance(exc.value, ScenarioError)
    msg = str(exc.value)
    assert "\n" not in msg and f"'{field}'" in msg and allowed in msg
    with pytest.raises(ScenarioError, match="master.mass_kg"):
        pl.scenario("wall-contact", master__mass_kg=-1)


def test_unknown_scenario_names_the_built_ins():
    with pytest.raises(ScenarioError, match="wall-contact"):
        pl.scenario("no-such-scenario")


# --- runs ----------------------------------------------------------------------------------------
def test_simulate_returns_a_run_equal_to_the_engine_trace(short, run):
    from passivelink.engine.simulate import simulate

    ref = simulate(short, "proposed")
    assert isinstance(run, pl.Run) and isinstance(run, pl.Trace)
    assert np.array_equal(run.array, ref.array, equal_nan=True) and run.columns == ref.columns
    assert run.metrics() == metrics(ref)
    assert pl.simulate("wall-contact", "tdpa", engine="compiled").scenario == pl.scenario("wall-contact")
    with pytest.raises(ValueError, match="allowed: compiled, reference"):
        pl.simulate(short, "proposed", engine="fast")


def test_read_trace_gives_a_run(run, tmp_path):
    back = pl.read_trace(run.to_parquet(tmp_path / "t.parquet"))
    assert isinstance(back, pl.Run)
    assert np.array_equal(back.array, run.array, equal_nan=True) and back.metrics() == run.metrics()


def test_to_pandas_is_indexed_by_time_with_units(run):
    pd = pytest.importorskip("pandas", reason="the notebook extra (pandas) is not installed")
    df = run.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.index.name == "t"
    assert np.array_equal(df.index.to_numpy(), run.t)
    assert list(df.columns) == [c for c in run.columns if c != "t"]
    for c in df.columns:
        assert np.array_equal(df[c].to_numpy(), run[c], equal_nan=True), c
    assert df.attrs["units"]["x_m"] == "m" and df.attrs["units"]["E_m"] == "J" and df.attrs["units"]["beta"] == "m/(N s)"
    assert df.attrs["controller"] == "proposed" and df.attrs["scenario"] == "wall-contact"


def test_to_xarray_carries_units_and_the_scenario(run):
    pytest.importorskip("xarray", reason="the notebook extra (xarray) is not installed")
    ds = run.to_xarray()
    assert ds["x_s"].dims == ("t",) and np.array_equal(ds["t"].values, run.t)
    for c in run.columns:
        if c in L.TRACE:
            assert ds[c].attrs["units"] == L.TRACE.field(c).unit, c
            assert ds[c].attrs["long_name"] == L.TRACE.field(c).doc, c
    assert from_toml(ds.attrs["scenario_toml"]) == run.scenario
    assert ds.attrs["controller"] == "proposed" and ds.attrs["diverged"] == 0


def test_a_missing_optional_package_says_how_to_install_it(run, monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray now raises ImportError
    with pytest.raises(ImportError, match=r"passivelink\[notebook\]"):
        run.to_xarray()


def test_compare_is_one_row_per_controller_with_every_metric(short):
    pd = pytest.importorskip("pandas", reason="the notebook extra (pandas) is not installed")
    table = pl.compare(short, ["tdpa", "proposed"])
    assert isinstance(table, pd.DataFrame)
    assert list(table.columns) == ["scenario", "controller", *METRIC_NAMES]
    assert list(table["controller"]) == ["tdpa", "proposed"]
    for _, row in table.iterrows():
        m = pl.simulate(short, row["controller"]).metrics()
        for k in ("rms_position_error_m", "max_position_error_m", "contact_onsets"):
            assert row[k] == m[k]
    assert list(pl.compare(short, "tdpa,proposed")["controller"]) == ["tdpa", "proposed"]


def test_compare_without_pandas_returns_the_rows(short, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    rows = pl.compare(short, ["direct"])
    assert isinstance(rows, list) and rows[0]["controller"] == "direct" and rows[0]["scenario"] == short.name
    assert list(rows[0]) == ["scenario", "controller", *METRIC_NAMES]
    assert rows[0]["passivity_violations"] is None  # direct: does not apply, not a sentinel


def test_plot_draws_on_the_given_axes_with_units(run):
    import matplotlib

    matplotlib.use("Agg")  # this test process draws off screen; the library never picks a backend
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    try:
        assert run.plot(ax=ax) is ax
        assert [ln.get_label() for ln in ax.lines] == ["x_m [m]", "x_s [m]"]
        assert np.array_equal(ax.lines[0].get_xdata(), run.t) and np.array_equal(ax.lines[1].get_ydata(), run["x_s"])
        assert ax.get_xlabel() == "time [s]" and ax.get_ylabel() == "[m]"
        ax2 = run.plot(["f_e", "E_m"], ax=fig.add_subplot(2, 1, 2), lw=0.5)
        assert [ln.get_label() for ln in ax2.lines] == ["f_e [N]", "E_m [J]"] and ax2.get_ylabel() == ""
        assert ax2.lines[0].get_linewidth() == 0.5
    finally:
        plt.close(fig)


# --- the package: what importing it does ----------------------------------------------------------
def test_import_passivelink_loads_nothing_heavy():
    r = _py("import sys, passivelink as pl\n"
            "heavy = sorted(m for m in ('numpy', 'numba', 'pydantic', 'matplotlib', 'pyarrow', 'scipy', 'dask',"
            " 'pandas', 'passivelink.api') if m in sys.modules)\n"
            "print(heavy, pl.__version__)")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[]", pl.__version__]


def test_no_module_of_passivelink_switches_the_matplotlib_backend():
    # Jupyter's inline backend must survive `import passivelink` and tr.plot(): matplotlib.use is
    # never called and the backend the environment chose (here: svg) is still the one in use
    # after importing every module that draws figures and plotting a run.
    code = """
import matplotlib
calls = []
matplotlib.use = lambda *a, **k: calls.append(a)
import passivelink as pl
import passivelink.analysis.plots, passivelink.paper.figures, passivelink.paper.report, passivelink.sweep.plots
run = pl.simulate(pl.scenario("free-motion", simulation__duration_s=0.5), "direct")
ax = run.plot()
print(calls, matplotlib.get_backend(), type(ax).__name__)
"""
    r = _py(code, MPLBACKEND="svg")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[]", "svg", "Axes"]


def test_the_cli_draws_with_agg_and_gives_the_environment_back(tmp_path):
    code = f"""
import os, sys
from passivelink.cli.main import main
try:
    main(["run", "free-motion", "-c", "direct", "--set", "simulation.duration_s=0.2", "--out", {str(tmp_path)!r}])
except SystemExit as e:
    assert e.code == 0
import matplotlib
print(matplotlib.get_backend(), os.environ.get("MPLBACKEND"))
"""
    # drawn in this process (by default a forked child draws, cli/output_process.py, and this one
    # never loads matplotlib)
    r = _py(code, MPLBACKEND="svg", PASSIVELINK_OUTPUT_PROCESS="0")
    assert r.returncode == 0, r.stderr
    assert [w.lower() for w in r.stdout.split()[-2:]] == ["agg", "svg"]
    assert (tmp_path / "figure.png").stat().st_size > 0


def test_every_public_name_resolves_and_the_lists_agree():
    assert set(pl.__all__) == set(api.__all__) | {"__version__"}
    for name in pl.__all__:
        assert getattr(pl, name) is not None, name
    assert set(api.__all__) <= set(dir(pl))
    assert pl.Run is api.Run and pl.simulate is api.simulate
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        pl.nope  # noqa: B018


def _missing_docstrings(namespace: dict[str, object]) -> list[str]:
    """Public names (and the public methods/properties of public classes, as defined in this
    project) without a docstring."""
    missing = []
    for name, obj in namespace.items():
        if not (obj.__doc__ or "").strip():
            missing.append(name)
        if inspect.isclass(obj):
            for klass in obj.__mro__:
                if not klass.__module__.startswith(("passivelink", "test_api")):
                    continue
                for attr, member in vars(klass).items():
                    if attr.startswith("_"):
                        continue
                    fn = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                    if callable(fn) or isinstance(member, property):
                        if not (getattr(fn, "__doc__", None) or "").strip():
                            missing.append(f"{name}.{attr}")
    return missing


def test_every_public_name_has_a_docstring():
    names = {n: getattr(pl, n) for n in pl.__all__ if n != "__version__"}
    names["passivelink"] = pl
    names["passivelink.api"] = api
    assert not _missing_docstrings(names), "no docstring: " + ", ".join(_missing_docstrings(names))


def test_the_docstring_check_finds_a_missing_one():
    class Documented:
        """Has one."""

        def fine(self):
            """Has one."""

        def bare(self):
            pass

        @property
        def prop(self):
            return 1

    def bare_function():
        pass

    assert _missing_docstrings({"Documented": Documented, "bare_function": bare_function}) == [
        "Documented.bare", "Documented.prop", "bare_function"]


def test_the_package_ships_its_type_marker():
    assert (ROOT / "src" / "passivelink" / "py.typed").is_file()
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in conf["tool"]["setuptools"]["package-data"]["passivelink"]
    hints = inspect.get_annotations(api.simulate)
    assert hints["return"] == "Run" and "controller" in hints
    notebook = conf["project"]["optional-dependencies"]["notebook"]
    assert {r.split(">")[0] for r in notebook} >= {"pandas", "xarray", "ipykernel", "nbclient", "nbformat"}
    install = next(ln for ln in (ROOT / "Makefile").read_text().splitlines() if "pip install -q -e" in ln)
    assert "notebook" in re.search(r"\.\[([\w,]+)\]", install).group(1).split(","), "CI must install the extra"



@settings(max_examples=40, deadline=None)
@given(delay=st.floats(min_value=0.0, max_value=2.0, allow_nan=False), mass=st.floats(max_value=0.0, allow_nan=False,
                                                                                      allow_infinity=False))
def test_with_is_the_set_override_and_rejects_what_a_file_would(delay, mass):
    sc = load_scenario("wall-contact")
    assert sc.with_(channel__forward__delay__value_s=delay) == load_scenario(
        "wall-contact", [f"channel.forward.delay.value_s={delay!r}"])
    with pytest.raises(ScenarioError, match=r"'master.mass_kg': must be in \[1e-09, 1e\+06\] kg"):
        sc.with_(master__mass_kg=mass)
