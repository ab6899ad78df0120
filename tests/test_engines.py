"""The reference (interpreted) and compiled engines run the same loop: traces must be identical."""

import numpy as np
import pytest

from passivelink.controllers import CONTROLLERS
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg

CHANNELS = {
    "constant": cfg.Link(delay=cfg.ConstantDelay(value_s=0.08)),
    "sinusoidal": cfg.Link(delay=cfg.SinusoidalDelay(mean_s=0.1, amplitude_s=0.05, frequency_hz=1.0)),
    "uniform+bernoulli": cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.12),
                                  loss=cfg.BernoulliLoss(probability=0.2)),
    "normal+gilbert": cfg.Link(delay=cfg.NormalDelay(mean_s=0.1, std_s=0.03, low_s=0.02, high_s=0.3),
                               loss=cfg.GilbertElliottLoss(p_good_to_bad=0.02, p_bad_to_good=0.2)),
    "exponential": cfg.Link(delay=cfg.ExponentialDelay(shift_s=0.03, scale_s=0.03, max_s=0.5)),
}


@pytest.mark.parametrize("controller", list(CONTROLLERS))
@pytest.mark.parametrize("channel", list(CHANNELS))
def test_compiled_engine_is_bit_identical_to_reference(scenario_factory, controller, channel):
    link = CHANNELS[channel]
    sc = scenario_factory(duration_s=1.0, walls=[cfg.Wall(position_m=0.006)], fwd=link, bwd=link)
    a = simulate(sc, controller, engine="reference")
    b = simulate(sc, controller, engine="compiled")
    assert a.diverged == b.diverged
    # Tolerance: none. Same operations in the same order on IEEE doubles.
    assert np.array_equal(a.array, b.array, equal_nan=True)
