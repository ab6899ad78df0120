"""The reference (interpreted) and compiled engines run the same loop: traces must be identical."""

import numpy as np
import pytest

from passivelink.controllers import CONTROLLERS
from passivelink.engine.simulate import simulate
from passivelink.scenario import config as cfg


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_compiled_engine_is_bit_identical_to_reference(scenario_factory, controller, channel):
    # channel: every link of conftest.CHANNELS
    sc = scenario_factory(duration_s=1.0, walls=[cfg.Wall(position_m=0.006)], fwd=channel, bwd=channel)
    a = simulate(sc, controller, engine="reference")
    b = simulate(sc, controller, engine="compiled")
    assert a.diverged == b.diverged
    # Tolerance: none. Same operations in the same order on IEEE doubles.
    assert np.array_equal(a.array, b.array, equal_nan=True)
