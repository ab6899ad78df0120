"""Sampled control (control.rendering = "sampled"): what the halves observe is what the actuators do."""

import numpy as np
import pytest

from passivelink.engine.simulate import simulate
from passivelink.paper.control_rate import sampled_overrides
from passivelink.scenario.loader import load_scenario


@pytest.mark.parametrize("preset", ["paper-simulation", "paper-experiment", "wall-contact"])
@pytest.mark.parametrize("controller", ["r-passivity", "power-pc", "proposed"])
def test_the_slave_reports_the_force_its_actuator_applies(preset, controller):
    """Sampled: the slave's force (observed by eq 28, limited by its PC, sent back) is the held
    command after saturation, which is what the actuator applies over the period -- to rounding,
    in contact, at wall release and with encoders (paper-experiment). Under ideal-servo rendering
    the half predicts the end-of-period rendering instead and misses it (0.8-56 mN here; docs/paper.md)."""
    for rendering, bound in ((sampled_overrides(5000.0), 1e-12), (["control.rendering=ideal-servo"], None)):
        tr = simulate(load_scenario(preset, rendering), controller)
        assert not tr.diverged
        moving = np.abs(tr["r_sd"]) > 1e-4  # P_ch_s = f_sent r_sd: the sent force where r_sd is not tiny
        f_sent = tr["P_ch_s"][moving] / tr["r_sd"][moving]
        err = np.max(np.abs(f_sent - tr["f_s"][moving]))
        if bound is not None:
            assert err <= bound * max(1.0, np.max(np.abs(tr["f_s"])))
        else:
            assert err > 1e-5  # measured 0.8-56 mN
