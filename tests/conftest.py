"""Shared fixtures: small scenarios built in code."""

import warnings

import pytest

from passivelink.scenario import config as cfg


def make_scenario(delay_s=0.05, duration_s=2.0, walls=(), seed=0, fwd=None, bwd=None, **gains):
    link = cfg.Link(delay=cfg.ConstantDelay(value_s=delay_s))
    return cfg.Scenario(
        name="test",
        simulation=cfg.Simulation(duration_s=duration_s, seed=seed),
        environment=cfg.Environment(walls=list(walls)),
        channel=cfg.Channel(forward=fwd or link, backward=bwd or link),
        operator=cfg.Operator(reference=cfg.Sinusoid(amplitude_m=0.01, frequency_hz=0.5)),
        gains=cfg.Gains(**gains),
    )


@pytest.fixture
def scenario_factory():
    return make_scenario


@pytest.fixture(autouse=True)
def _quiet_r_passivity_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module="passivelink")
        yield
