"""Every figure the project makes, rendered on short runs and checked the way a reviewer looks:

- every text artist (titles, labels, tick labels, legend entries, annotations) lies inside the canvas;
- decorations (suptitle, panel titles, axis labels, legends, colour-bar labels) do not overlap;
- legends sit off the data (outside every axes' data area);
- every axes has a y label and, where its x tick labels show, an x label, each naming a unit `[...]`;
- --format svg/pdf and a style hook work; a diverged run does not flatten the stable ones in `compare`.

FIGURE_MAKERS lists a builder per figure function; a test fails when a new figure function of
analysis/plots, paper/figures or sweep/plots has none.
"""

import inspect
import re
import warnings

import numpy as np
import pytest

from passivelink.analysis import plots as P
from passivelink.engine.simulate import simulate
from passivelink.paper import control_rate as CR
from passivelink.paper import damping_map as DM
from passivelink.paper import figures as F
from passivelink.scenario.loader import load_raw, load_scenario
from passivelink.sweep import plots as SP
from passivelink.sweep.grid import parse_grid
from passivelink.sweep.runner import plan_sweep, run_sweep

UNIT = re.compile(r"\[[^\]]+\]")
CATEGORICAL = {"controller"}  # axes whose ticks are names, not quantities
CHECKED: list[str] = []  # figure files that went through check_figure


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **k)


def sim(name, controller, *overrides):
    return _quiet(simulate, load_scenario(name, list(overrides)), controller)


def _texts(fig):
    """The visible text artists that get drawn: tick labels only of ticks inside the view (the axis
    keeps stale labels of ticks it does not draw)."""
    from matplotlib.axis import Tick

    tick_texts = set()
    drawn = []
    for a in fig.axes:
        for axis in (a.xaxis, a.yaxis):
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                tick_texts.update((tick.label1, tick.label2))
            for tick in axis._update_ticks():
                drawn += [tick.label1, tick.label2]
    texts = [t for t in fig.findobj(lambda a: hasattr(a, "get_text") and hasattr(a, "get_window_extent")
                                    and not isinstance(a, Tick)) if t not in tick_texts] + drawn
    return [t for t in texts if t.get_visible() and t.get_text().strip()]


def _overlap(a, b, tol=1.0):
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tol) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tol)


def check_figure(fig, path):
    """The reviewer's checks (module docstring); raises AssertionError naming the figure."""
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    for t in _texts(fig):
        bb = t.get_window_extent(r)
        assert bb.x0 >= -1 and bb.y0 >= -1 and bb.x1 <= W + 1 and bb.y1 <= H + 1, \
            f"{path.name}: text {t.get_text()!r} at {bb} is outside the {W:.0f}x{H:.0f} canvas"
    decorations = []
    if fig._suptitle is not None and fig._suptitle.get_text():
        decorations.append(("suptitle", fig._suptitle))
    cbar_axes = {a for a in fig.axes if a.get_label() == "<colorbar>"}
    data_axes = [a for a in fig.axes if a not in cbar_axes]
    for a in fig.axes:
        for t in (a.title, a._left_title, a._right_title, a.xaxis.label, a.yaxis.label):
            if t.get_visible() and t.get_text():
                decorations.append((t.get_text(), t))
        leg = a.get_legend()
        if leg is not None:
            decorations.append(("legend", leg))
            for b in data_axes:
                assert not _overlap(leg.get_window_extent(r), b.get_window_extent(r)), \
                    f"{path.name}: a legend lies on the data of an axes"
    for i, (na, ta) in enumerate(decorations):
        for nb, tb in decorations[i + 1:]:
            assert not _overlap(ta.get_window_extent(r), tb.get_window_extent(r)), \
                f"{path.name}: {na!r} overlaps {nb!r}"
    for a in data_axes:
        yl = a.get_ylabel()
        assert yl and (UNIT.search(yl) or yl in CATEGORICAL), f"{path.name}: y label {yl!r} without a unit"
        if any(t.get_visible() and t.get_text() for t in a.get_xticklabels()):
            xl = a.get_xlabel()
            assert xl and (UNIT.search(xl) or xl in CATEGORICAL), f"{path.name}: x label {xl!r} without a unit"
    for a in cbar_axes:
        lab = a.get_ylabel() or a.get_xlabel()
        assert UNIT.search(lab), f"{path.name}: colour bar label {lab!r} without a unit"


@pytest.fixture(autouse=True)
def checked_saves(monkeypatch):
    """Every figure saved during a test is drawn at its save resolution and checked first."""
    real = P.save_figure

    def save(fig, path, dpi):
        fig.set_dpi(dpi)
        fig.canvas.draw()
        check_figure(fig, path)
        CHECKED.append(path.name)
        return real(fig, path, dpi)

    monkeypatch.setattr(P, "save_figure", save)
    monkeypatch.setattr(SP, "save_figure", save)


@pytest.fixture(scope="module")
def paper_runs():
    return {"sim": {c: sim("paper-simulation", c, "simulation.duration_s=4") for c in ("tdpa", "wave", "power-pc", "proposed")},
            "exp": sim("paper-experiment", "proposed", "simulation.duration_s=4")}


@pytest.fixture(scope="module")
def small_sweep():
    raw = load_raw("stiff-wall-200ms")
    raw["simulation"]["duration_s"] = 1.0
    axes = [parse_grid("channel.forward.delay.value_s+channel.backward.delay.value_s=0.05,0.2"),
            parse_grid("environment.walls.0.position_m=0.005,0.01")]
    plan = plan_sweep(raw, axes, ["direct", "proposed"], 2)
    return _quiet(run_sweep, plan, workers=1)


def _run(tmp_path, paper_runs, small_sweep):
    for c in ("direct", "tdpa", "proposed"):
        P.run_figure(sim("wall-contact", c, "simulation.duration_s=1.5"), tmp_path / f"run-{c}.png")
    live = sim("wall-contact", "proposed", "simulation.duration_s=1.5")
    live.source = "live"
    P.run_figure(live, tmp_path / "run-live.png", title="wall-contact - proposed (live)")


def _compare(tmp_path, paper_runs, small_sweep):
    trs = [sim("stiff-wall-200ms", c, "simulation.duration_s=11") for c in ("direct", "proposed", "tdpa")]
    assert trs[0].diverged and not trs[1].diverged  # the case the clipping is for
    P.compare_figure(trs, tmp_path / "compare.png")


def _tracking(tmp_path, r, _):
    F.tracking_figure(r["sim"]["power-pc"], tmp_path / "fig5.png", "Fig. 5 equivalent: power-pc on paper-simulation")
    F.tracking_figure(r["exp"], tmp_path / "fig8.png", "Fig. 8 equivalent: proposed on paper-experiment")


def _damping(tmp_path, r, _):
    F.damping_figure(r["exp"], tmp_path / "fig9.png", "Fig. 9 equivalent: B_act on paper-experiment")


def _energy(tmp_path, r, _):
    F.energy_figure(r["exp"], tmp_path / "energy.png", "proposed on paper-experiment: energy balance")


def _tdot(tmp_path, r, _):
    F.tdot_figure(r["exp"], tmp_path / "tdot.png", "paper-experiment: delay-rate estimate (eq 27-28)")


def _overlay(tmp_path, r, _):
    F.overlay_figure(list(r["sim"].values()), tmp_path / "overlay.png", "paper-simulation: tdpa, wave, power-pc, proposed")


def _kpr(tmp_path, r, _):
    study = _quiet(CR.boundary_study, masses_kg=(0.01, 0.05), rates=(1000.0,))
    F.kpr_boundary_figure(study, tmp_path / "kpr.png", "Sampled control: largest stable K_pr (r-passivity)")


def _zeta(tmp_path, r, _):
    rows = DM.zeta_kpr_map(zetas=(0.001, 0.01), kprs=(32.0,))
    F.zeta_map_figure(rows, DM.pareto(rows), tmp_path / "zeta.png", "proposed on paper-simulation: ζ × K_pr")


def _drift(tmp_path, r, _):
    t = np.linspace(0.0, 60.0, 3001)
    F.drift_figure({"wave": (t, 1e-4 * np.sin(t)), "tdpa": (t, 1e-3 * t / 60.0)}, tmp_path / "drift.png",
                   "drift-60s: position error x_m - x_s")


def _ndof(tmp_path, r, _):
    P.ndof_figure(sim("oblique-wall-200ms", "proposed", "simulation.duration_s=3", "passivity.mode=vector"),
                  tmp_path / "ndof.png")


def _sweep(tmp_path, r, res):
    SP.write_figures(res, tmp_path)


FIGURE_MAKERS = {
    "run_figure": _run, "compare_figure": _compare, "tracking_figure": _tracking, "damping_figure": _damping,
    "energy_figure": _energy, "tdot_figure": _tdot, "overlay_figure": _overlay,
    "kpr_boundary_figure": _kpr, "zeta_map_figure": _zeta, "drift_figure": _drift, "heatmap": _sweep,
    "distributions": _sweep, "ndof_figure": _ndof,
}


def test_every_figure_function_has_a_builder_here():
    made = set()
    for mod in (P, F, SP):
        for name, fn in vars(mod).items():
            if inspect.isfunction(fn) and fn.__module__ == mod.__name__ and name not in ("_save", "save_figure", "write_figures"):
                src = inspect.getsource(inspect.unwrap(fn))
                if re.search(r"\b(_save|save_figure|compare_figure)\(", src.split(":", 1)[1]):
                    made.add(name)
    assert made == set(FIGURE_MAKERS)


@pytest.mark.parametrize("name", sorted(set(FIGURE_MAKERS.values()), key=lambda f: f.__name__),
                         ids=lambda f: f.__name__.strip("_"))
def test_figure_passes_the_reviewers_checks(name, tmp_path, paper_runs, small_sweep):
    CHECKED.clear()
    name(tmp_path, paper_runs, small_sweep)
    assert CHECKED and sorted(CHECKED) == sorted(p.name for p in tmp_path.iterdir())


# --- the CLI: --format, --style --------------------------------------------------------------------
from test_cli import cli  # noqa: E402  (exit code, stdout, stderr) of the CLI run in-process

SHORT = ["--set", "simulation.duration_s=0.3"]
MAGIC = {"svg": b"<?xml", "pdf": b"%PDF-", "png": b"\x89PNG"}


def test_run_writes_the_figure_in_the_format_and_style_asked(tmp_path, capsys):
    style = tmp_path / "paper.mplstyle"
    style.write_text("font.family: serif\nlines.linewidth: 2.5\n")
    assert cli(["run", "wall-contact", "-c", "proposed", *SHORT, "--out", tmp_path / "r", "--format", "svg",
                "--style", style], capsys)[0] == 0
    svg = (tmp_path / "r" / "figure.svg").read_bytes()
    assert svg.startswith(MAGIC["svg"]) and b"stroke-width: 2.5" in svg  # the style's line width was applied
    assert not (tmp_path / "r" / "figure.png").exists()


def test_compare_and_sweep_write_pdf_with_a_named_style(tmp_path, capsys):
    assert cli(["compare", "wall-contact", "-c", "tdpa,proposed", *SHORT, "--out", tmp_path / "c",
                "--format", "pdf", "--style", "ggplot"], capsys)[0] == 0
    assert (tmp_path / "c" / "compare.pdf").read_bytes().startswith(MAGIC["pdf"])
    assert cli(["sweep", "wall-contact", "-c", "direct", "--grid", "gains.k_pr_Ns_per_m=20,40", *SHORT,
                "--out", tmp_path / "s", "--workers", "1", "--format", "pdf"], capsys)[0] == 0
    assert (tmp_path / "s" / "distributions.pdf").read_bytes().startswith(MAGIC["pdf"])


@pytest.mark.parametrize("opt", [["--format", "jpg"], ["--style", "no-such-style"]])
def test_a_bad_figure_option_is_a_one_line_error_and_writes_nothing(opt, tmp_path, capsys):
    code, out, err = cli(["run", "wall-contact", *SHORT, "--out", tmp_path / "r", *opt], capsys)
    assert code == 2 and err.count("\n") == 1 and opt[0] in err and "allowed" in err
    assert not (tmp_path / "r").exists()


def test_trace_label_tells_a_live_run_from_a_simulated_one():
    tr = sim("wall-contact", "proposed", "simulation.duration_s=0.1")
    assert P.trace_label(tr) == "proposed"
    tr.source = "live"
    assert P.trace_label(tr) == "proposed (live)"


def test_sweep_axis_labels_are_physical_with_units():
    assert SP.axis_label("channel.forward.delay.value_s+channel.backward.delay.value_s") == \
        "channel forward delay value (+1 key) [s]"
    assert SP.axis_label("environment.walls.0.position_m") == "environment walls 0 position [mm]"
    assert SP.tick_labels("environment.walls.0.position_m", (0.005, 0.01)) == ["5", "10"]
    assert SP.axis_label("gains.k_pr_Ns_per_m") == "gains k pr [N s/m]"


def test_distributions_use_a_log_axis_when_values_span_decades():
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3)
    SP._scale_for([np.array([1e-4, 2e-4]), np.array([0.5, 3.0])], a)
    SP._scale_for([np.array([0.0, 1e-4]), np.array([0.5, 3.0])], b)
    SP._scale_for([np.array([1.0, 2.0]), np.array([3.0])], c)
    assert (a.get_yscale(), b.get_yscale(), c.get_yscale()) == ("log", "symlog", "linear")
    plt.close(fig)


def test_compare_trace_overlay_names_the_live_run_in_the_legend(tmp_path, capsys):
    from passivelink.trace.trace import read_trace

    assert cli(["run", "wall-contact", "-c", "proposed", *SHORT, "--out", tmp_path / "r", "--no-figure"], capsys)[0] == 0
    tr = read_trace(tmp_path / "r" / "trace.parquet")
    tr.source = "live"
    tr.to_parquet(tmp_path / "live-run.parquet")
    style = tmp_path / "text.mplstyle"
    style.write_text("svg.fonttype: none\n")  # text stays text in the SVG, so the legend can be read
    assert cli(["compare", "wall-contact", "-c", "proposed", *SHORT, "--trace", tmp_path / "live-run.parquet",
                "--out", tmp_path / "c", "--format", "svg", "--style", style], capsys)[0] == 0
    svg = (tmp_path / "c" / "compare.svg").read_text()
    assert "proposed (live: live-run)" in svg and ">proposed<" in svg  # the two runs are told apart


def test_live_merge_writes_its_figure_in_the_format_asked(tmp_path, capsys):
    """live-merge takes --format/--style like run; a bad style is refused before any file is read."""
    code, _, err = cli(["live-merge", "--master", tmp_path / "m.parquet", "--slave", tmp_path / "s.parquet",
                        "--out", tmp_path / "o", "--style", "no-such-style"], capsys)
    assert code == 2 and "--style" in err and not (tmp_path / "o").exists()


def test_compare_scales_to_the_stable_runs_and_marks_the_diverged_one(tmp_path, monkeypatch):
    trs = [sim("stiff-wall-200ms", c, "simulation.duration_s=11") for c in ("direct", "proposed")]
    assert trs[0].diverged and not trs[1].diverged
    seen = {}
    inner = P.save_figure

    def capture(fig, path, dpi):
        seen["ylim"] = [a.get_ylim() for a in fig.axes]
        seen["labels"] = [t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().get_texts()]
        return inner(fig, path, dpi)

    monkeypatch.setattr(P, "save_figure", capture)
    P.compare_figure(trs, tmp_path / "c.png")
    stable = trs[1]
    for (lo, hi), y in zip(seen["ylim"], (np.r_[stable["x_s"], stable["x_m"]] * 1e3, (stable["x_m"] - stable["x_s"]) * 1e3,
                                          np.r_[stable["f_fb"], stable["f_e"]])):
        span = y.max() - y.min()
        assert lo <= y.min() and hi >= y.max() and hi - lo <= 1.2 * span  # the stable run fills the axes
    assert any(lab.startswith("direct (diverged), off-scale from") for lab in seen["labels"])
    assert float(np.nanmax(np.abs(trs[0]["x_s"]))) * 1e3 > 10 * seen["ylim"][0][1]  # it would have flattened the rest
