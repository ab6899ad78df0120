"""Hypothesis strategies shared by the property tests (random delayed, lossy scenarios)."""

from hypothesis import strategies as st

from passivelink.scenario import config as cfg

# Random uniform delay (low .. low + spread, each way), Bernoulli loss, r-controller gains and wall
# stiffness: the space the r-passivity family's invariants are searched over.
R_FAMILY = dict(
    low=st.floats(0.0, 0.2),
    spread=st.floats(0.0, 0.2),
    loss=st.floats(0.0, 0.3),
    k_pr=st.floats(2.0, 80.0),
    lam=st.floats(0.2, 6.0),
    b=st.floats(5.0, 400.0),
    wall_k=st.floats(0.0, 20000.0),
    seed=st.integers(0, 1000),
)


def r_family_scenario(low, spread, loss, k_pr, lam, b, wall_k, seed, **gains) -> cfg.Scenario:
    """A 1.5 s scenario: 10 mm, 1 Hz hand motion against a wall at 5 mm over the random channel."""
    link = cfg.Link(delay=cfg.UniformDelay(low_s=low, high_s=low + spread),
                    loss=cfg.BernoulliLoss(probability=loss))
    return cfg.Scenario(
        simulation=cfg.Simulation(duration_s=1.5, seed=seed),
        channel=cfg.Channel(forward=link, backward=link),
        environment=cfg.Environment(walls=[cfg.Wall(position_m=0.005, stiffness_N_per_m=wall_k)]),
        operator=cfg.Operator(reference=cfg.Sinusoid(amplitude_m=0.01, frequency_hz=1.0)),
        gains=cfg.Gains(k_pr_Ns_per_m=k_pr, lambda_per_s=lam, observer_impedance_Ns_per_m=b, **gains),
    )
