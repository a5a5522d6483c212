"""Property: the Monte-Carlo failure rate never significantly exceeds Thm. 3's Freedman bound."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.reduced import disturbances
from testbed.reduced import model as reduced

TRIALS = 500


@settings(max_examples=50, deadline=None)
@given(
    alpha=st.floats(0.9, 1.0),
    dmax=st.floats(0.001, 0.15),
    dist=st.sampled_from(disturbances.DISTRIBUTIONS),
    steps=st.integers(5, 75),
    legacy=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_lower_ci_never_exceeds_freedman_bound(alpha, dmax, dist, steps, legacy, seed):
    base = reduced.Scenario()
    scenario = reduced.Scenario(duration=(steps + 0.5) * base.hlip.t_ssp)
    assert scenario.steps == steps
    res = reduced.simulate(
        scenario, alpha, dmax, TRIALS, dist, np.random.SeedSequence(seed), legacy=legacy, n_paths=1
    )
    low, _ = res.ci()
    bound = res.bound()
    assert bound.shape == (steps + 1,)
    assert np.all(low <= bound + 1e-12), (np.max(low - bound), res.failures[-1], bound[-1])
