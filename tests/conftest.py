"""Shared fixtures: small scenarios built in code."""

import os
import signal
import warnings

import pytest
from hypothesis import settings

from passivelink.scenario import config as cfg

# No wall-clock deadlines: the first example of a property may compile a Numba function (seconds
# on a cold cache) and the suite must pass on a loaded machine; tests judge results, not speed.
settings.register_profile("passivelink", deadline=None)
settings.load_profile("passivelink")

# The suite draws its figures off screen. The library never picks a matplotlib backend (it must not
# switch a notebook's; tests/test_api.py), the CLI picks Agg; tests that call the plotting functions
# directly get Agg here unless the environment chose one.
os.environ.setdefault("MPLBACKEND", "Agg")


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


# One link of every delay / loss model family (both directions use the same link in the tests).
CHANNELS = {
    "constant": cfg.Link(delay=cfg.ConstantDelay(value_s=0.08)),
    "sinusoidal": cfg.Link(delay=cfg.SinusoidalDelay(mean_s=0.1, amplitude_s=0.05, frequency_hz=1.0)),
    "uniform+bernoulli": cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.12),
                                  loss=cfg.BernoulliLoss(probability=0.2)),
    "normal+gilbert": cfg.Link(delay=cfg.NormalDelay(mean_s=0.1, std_s=0.03, low_s=0.02, high_s=0.3),
                               loss=cfg.GilbertElliottLoss(p_good_to_bad=0.02, p_bad_to_good=0.2)),
    "exponential": cfg.Link(delay=cfg.ExponentialDelay(shift_s=0.03, scale_s=0.03, max_s=0.5)),
}


@pytest.fixture
def channels():
    """The links above by name (a fresh dict: a test may add its own)."""
    return dict(CHANNELS)


@pytest.fixture(params=list(CHANNELS))
def channel(request):
    """Each link of CHANNELS in turn (the test id names it)."""
    return CHANNELS[request.param]


@pytest.fixture(autouse=True)
def _quiet_r_passivity_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module="passivelink")
        yield


def sigint_as_a_terminal_gives_it():
    """preexec_fn for processes a test interrupts with SIGINT: the default disposition, as a
    foreground process in a terminal has it. A test run started in the background (nohup, `&`,
    some CI runners) inherits SIGINT ignored, and Python then never raises KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
