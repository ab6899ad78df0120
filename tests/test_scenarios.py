"""Every built-in scenario: loads, is documented, `show` round-trips, runs deterministically.

Parametrized over builtin_names(), so scenarios added later are covered without editing this file.
The determinism check runs each scenario in full with its own controller (compiled, milliseconds
per scenario); the other runs are cut to at most RUN_S of simulated time.
"""

import numpy as np
import pytest

from passivelink.controllers import CONTROLLERS
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg
from passivelink.scenario.loader import builtin_names, from_toml, load_scenario, to_toml

NAMES = builtin_names()
RUN_S = 2.0


def short(name, **extra):
    sc = load_scenario(name)
    over = [f"simulation.duration_s={min(sc.simulation.duration_s, RUN_S)}"]
    over += [f"{k}={v}" for k, v in extra.items()]
    return load_scenario(name, over)


def test_the_issue_2_scenarios_are_built_in():
    assert {"free-motion", "wall-contact", "random-delay-loss", "drift-60s", "stiff-wall-200ms"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_builtin_scenario_loads_and_describes_itself(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.description.strip()
    assert sc.controller in CONTROLLERS
    assert sc.n_steps >= 1


@pytest.mark.parametrize("name", NAMES)
def test_show_output_is_a_scenario_file_for_the_same_scenario(name):
    sc = load_scenario(name)
    text = to_toml(sc)
    back = from_toml(text)
    assert back == sc
    assert to_toml(back) == text  # a fixed point: showing a shown scenario changes nothing


@pytest.mark.parametrize("name", NAMES)
def test_builtin_scenario_runs_deterministically(name):
    a = simulate(load_scenario(name))
    b = simulate(load_scenario(name))  # loaded afresh: nothing carried over between runs
    assert a.diverged == b.diverged
    assert np.array_equal(a.array, b.array, equal_nan=True)  # bit for bit
    assert a.array.shape[0] > 0


@pytest.mark.parametrize("name", NAMES)
def test_run_from_the_shown_toml_equals_the_builtin_run(name):
    sc = short(name)
    a = simulate(sc, "tdpa")
    b = simulate(from_toml(to_toml(sc)), "tdpa")
    assert np.array_equal(a.array, b.array, equal_nan=True)


def _random_channel(sc):
    links = (sc.channel.forward, sc.channel.backward)
    return any(not isinstance(l.delay, (cfg.ConstantDelay, cfg.SinusoidalDelay, cfg.TraceDelay))
               or not isinstance(l.loss, cfg.NoLoss) for l in links)


@pytest.mark.parametrize("name", [n for n in NAMES if _random_channel(load_scenario(n))])
def test_the_seed_is_what_makes_a_random_channel_repeat(name):
    sc = short(name)
    seed = sc.simulation.seed
    a = simulate(sc, "wave")
    b = simulate(short(name, **{"simulation.seed": seed + 1}), "wave")
    assert not np.array_equal(a["delay_fwd"], b["delay_fwd"], equal_nan=True)
    assert not np.array_equal(a.array, b.array, equal_nan=True)


# --- docs/scenario-format.md is generated from the models ---------------------------------------
def _doc_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "make_scenario_doc.py"
    spec = importlib.util.spec_from_file_location("make_scenario_doc", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_scenario_field_has_a_unit_and_a_description():
    # A new field needs an SI suffix (or an entry in NAMED_UNITS) and a comment in config.py
    # (or an entry in EXTRA): otherwise it would reach users undocumented.
    assert _doc_script().undocumented() == []


def test_scenario_format_doc_is_up_to_date():
    mod = _doc_script()
    assert mod.DOC.read_text() == mod.render(), "run: .venv/bin/python scripts/make_scenario_doc.py"
