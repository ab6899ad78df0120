"""Gilbert-Elliott chains drawn in vectorised blocks (issue 14): the same states, and the same
generator state afterwards, as the run-by-run definition; batch runs on such channels equal
simulate()."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.analysis.metrics import metrics, metrics_from_vector
from passivelink.engine.batch import simulate_batch
from passivelink.engine.simulate import simulate
from passivelink.channel.models import gilbert_elliott_states, gilbert_elliott_states_loop
from passivelink.scenario import config as cfg

PROBABILITIES = st.one_of(st.sampled_from([0.0, 5e-324, 1e-300, 1e-6, 0.01, 1 / 3, 0.3333333333333333, 0.5, 1.0]),
                          st.floats(0.0, 1.0))


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 25_000), p_gb=PROBABILITIES, p_bg=PROBABILITIES, seed=st.integers(0, 2**63 - 1))
def test_blocks_draw_the_chain_of_the_run_by_run_loop(n, p_gb, p_bg, seed):
    a, b = np.random.default_rng([seed, 1, 1]), np.random.default_rng([seed, 1, 1])
    got, want = gilbert_elliott_states(a, n, p_gb, p_bg), gilbert_elliott_states_loop(b, n, p_gb, p_bg)
    assert got.dtype == bool and got.shape == (n,)
    assert np.array_equal(got, want)
    # the losses are drawn next from the same generator: it must be where the loop left it
    assert a.bit_generator.state == b.bit_generator.state


def test_batch_runs_on_a_gilbert_elliott_channel_equal_single_runs(scenario_factory):
    link = cfg.Link(delay=cfg.UniformDelay(low_s=0.02, high_s=0.12),
                    loss=cfg.GilbertElliottLoss(p_good_to_bad=0.05, p_bad_to_good=0.3, loss_bad=0.7))
    base = scenario_factory(duration_s=0.4, fwd=link, bwd=link)
    scs = [base.model_copy(update={"simulation": base.simulation.model_copy(update={"seed": s})}) for s in (1, 7, 2**40)]
    res = simulate_batch(scs, ["proposed", "tdpa", "proposed"])
    for i, (sc, c) in enumerate(zip(scs, ["proposed", "tdpa", "proposed"])):
        want = metrics(simulate(sc, c))
        got = metrics_from_vector(res.metrics[i])
        for k, v in want.items():
            assert (got[k] == v) or (v is None and got[k] is None) or (v != v and got[k] != got[k]), k
