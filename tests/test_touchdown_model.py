"""The touchdown-time model (controllers.timing.touchdown): its height reference against the walk's
own `SwingClock` after the re-timing, its crossing against a root of that reference found
independently (closed forms where there are some), its tick, and a walk that keeps the
placement model's decisions while the model moves only h_hat."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from controllers.swing import SwingClock
from controllers.timing.touchdown import SwingDescent

HEIGHT, SPEED, LATE, TICK = 0.07, 0.15, 0.4, 0.01
START, TARGET = np.array([0.0, -0.15, 0.002]), np.array([0.3, 0.1, 0.0])
DECISIONS = [(0.05, 0.15), (0.12, 0.1), (0.2, 0.13), (0.25, 0.04)]  # (t_d, r), s


def _descent(clock, t_d, foot_z, decay, decay_above=None):
    """The state at ``t_d`` on ``clock``; the rate above the reference ``decay`` unless given."""
    ref = clock.reference(START, TARGET, t_d, HEIGHT, SPEED, LATE)
    above = decay if decay_above is None else decay_above
    return SwingDescent(
        clock.phase(t_d), foot_z, START[2], TARGET[2], ref[0, 2], HEIGHT, SPEED, LATE, TICK, decay,
        above,
    )  # fmt: skip


def _retimed(t_d, r, duration=0.33):
    """The clock of a step planned at ``duration`` and re-timed at ``t_d`` to land ``r`` later."""
    clock = SwingClock(duration)
    clock.set_duration(t_d, t_d + r)
    return clock


def _clock_z(clock, t):
    return clock.reference(START, TARGET, t, HEIGHT, SPEED, LATE)[0, 2]


@pytest.mark.parametrize("t_d, r", DECISIONS)
def test_reference_is_the_clocks_after_the_retiming(t_d, r):
    clock = _retimed(t_d, r)
    d = _descent(clock, t_d, 0.0, 8.0)
    tau = np.linspace(0.0, r + 0.06, 61)
    want = [_clock_z(clock, t_d + t) for t in tau]
    np.testing.assert_allclose(d.reference(r, tau), want, atol=1e-12)


@pytest.mark.parametrize("t_d, r", DECISIONS)
def test_foot_on_its_reference_lands_at_the_planned_touchdown(t_d, r):
    clock = _retimed(t_d, r)
    d = _descent(clock, t_d, _clock_z(clock, t_d), 8.0)  # no error against the re-timed path
    assert d.crossing(r) == pytest.approx(r, abs=1e-9)


@pytest.mark.parametrize("t_d, r", DECISIONS)
@pytest.mark.parametrize("decay", [0.0, 8.0, 40.0])
@pytest.mark.parametrize("below", [0.002, 0.008, -0.01])
def test_crossing_is_the_root_of_the_clocks_path_minus_the_decaying_error(t_d, r, decay, below):
    """``below`` < 0: the foot above its reference, its error decaying at the other rate."""
    clock = _retimed(t_d, r)
    foot = _clock_z(clock, t_d) - below
    above = 0.5 * decay + 3.0  # a rate of its own
    d = _descent(clock, t_d, foot, decay, above)
    rate = decay if below > 0 else above

    def gap(t):  # the walk's reference minus the error, above the ground
        return _clock_z(clock, t_d + t) - below * np.exp(-rate * t) - TARGET[2]

    grid = np.linspace(0.0, r + 0.1, 4001)
    first = np.flatnonzero([gap(t) <= 0 for t in grid])[0]
    want = brentq(gap, grid[first - 1], grid[first], xtol=1e-14)
    assert d.crossing(r) == pytest.approx(want, abs=1e-9)
    assert (d.crossing(r) < r) == (below > 0)  # a foot below its reference lands early
    contact = d.contact(r)
    assert contact == pytest.approx(round(contact / TICK) * TICK, abs=1e-12)
    assert d.crossing(r) <= contact < d.crossing(r) + TICK


def test_small_error_lands_early_by_error_over_speed():
    """Near the touchdown the reference falls at ``touchdown_speed``: a foot ``e`` below it (not
    decaying) lands ``e / touchdown_speed`` early, to first order."""
    t_d, r = 0.2, 0.13
    clock = _retimed(t_d, r)
    for e in (1e-4, 3e-4):
        d = _descent(clock, t_d, _clock_z(clock, t_d) - e, 0.0)
        assert r - d.crossing(r) == pytest.approx(e / SPEED, rel=0.02)


def test_past_the_planned_touchdown_the_foot_descends_at_the_late_speed():
    clock = SwingClock(0.3)
    t_d = 0.33  # phase 1: the late descent, 0.03 s in
    z_ref = _clock_z(clock, t_d)
    assert z_ref == pytest.approx(TARGET[2] - LATE * 0.03)
    d = _descent(clock, t_d, 0.006, 0.0)
    assert d.phase >= 1.0
    assert d.crossing(0.0) == pytest.approx((0.006 - TARGET[2]) / LATE, abs=1e-9)
    on_ground = d._replace(foot_z=-0.001)
    assert on_ground.crossing(0.0) == 0.0 and on_ground.contact(0.0) == TICK  # the next tick
    with pytest.raises(ValueError, match="remaining time"):
        d.crossing(-0.01)
