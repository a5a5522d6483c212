"""testbed.study.commit_audit.touchdown_event: the decision as executed takes the placed foot and no
time left, whatever the placement and touchdown-time models predicted at the decision."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from controllers.dtcbf import Halfspace
from controllers.timing.commit import CommitEvent
from controllers.timing.expectation import SampleState
from controllers.timing.filter import StepChoice
from testbed.study.commit_audit import touchdown_event


def test_the_executed_decision_is_the_placed_foot_now():
    sample = SampleState(np.zeros(2), np.zeros(2), np.zeros(2), 0.1, False)
    row = Halfspace(np.array([1.0, 0.0]), 0.0)
    predicted = StepChoice(
        np.array([0.3, 0.1]), 0.12, 0.0, False, 0.0, row, np.array([0.28, 0.12]), 0.09
    )
    commit = CommitEvent(0, 1.0, sample, predicted.u, 0.12, predicted, np.zeros(2))
    impact = SimpleNamespace(landed_xy=np.array([1.31, 0.42]), stance_xy=np.array([1.0, 0.3]))
    at_impact = sample._replace(elapsed=0.3)
    controller = SimpleNamespace(
        commits=[commit], events=[impact], touchdown_samples=[at_impact], finals=[predicted]
    )
    event = touchdown_event(controller, 0)
    np.testing.assert_allclose(event.choice.landing, [0.31, 0.12], atol=1e-12)
    assert event.choice.lands == 0.0 and event.choice.r == 0.0
    assert event.sample is at_impact
    assert predicted.landing[0] == 0.28 and predicted.lands == 0.09  # the decision's own, kept
