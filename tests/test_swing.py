"""Swing trajectory: boundary conditions and derivatives by finite differences."""

import numpy as np

from controllers.swing import SwingClock, swing_rows

START, TARGET, T, H = np.array([0.0, 0.1, 0.0]), np.array([0.2, 0.3, 0.01]), 0.33, 0.08
POS, VEL, ACC = 0, 1, 2  # the rows of swing_rows


def test_boundary_conditions():
    a, b = swing_rows(START, TARGET, 0.0, T, H), swing_rows(START, TARGET, T, T, H)
    np.testing.assert_allclose(a[POS], START, atol=1e-15)
    np.testing.assert_allclose(b[POS], TARGET, atol=1e-15)
    for ref in (a, b):
        np.testing.assert_allclose(ref[VEL], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref[ACC], 0.0, atol=1e-9)
    mid = swing_rows(START, TARGET, T / 2, T, H)
    assert mid[POS][2] == np.float64(0.5 * (START[2] + TARGET[2]) + H)


def test_derivatives_match_finite_differences():
    eps = 1e-6
    for t in np.linspace(0.02, T - 0.02, 7):
        lo, mid, hi = (swing_rows(START, TARGET, t + d, T, H) for d in (-eps, 0.0, eps))
        np.testing.assert_allclose((hi[POS] - lo[POS]) / (2 * eps), mid[VEL], atol=1e-6)
        np.testing.assert_allclose((hi[VEL] - lo[VEL]) / (2 * eps), mid[ACC], atol=1e-4)


def test_touchdown_speed_is_met_at_the_target():
    ref = swing_rows(START, TARGET, T, T, H, touchdown_speed=0.2)
    np.testing.assert_allclose(ref[POS], TARGET, atol=1e-15)
    np.testing.assert_allclose(ref[VEL], [0.0, 0.0, -0.2], atol=1e-12)
    np.testing.assert_allclose(ref[ACC], 0.0, atol=1e-9)
    lift_off = swing_rows(START, TARGET, 0.0, T, H, touchdown_speed=0.2)
    np.testing.assert_allclose(lift_off[VEL], 0.0, atol=1e-12)
    eps = 1e-6
    for t in np.linspace(0.02, T - 0.02, 5):
        lo, mid, hi = (swing_rows(START, TARGET, t + d, T, H, 0.2) for d in (-eps, 0.0, eps))
        np.testing.assert_allclose((hi[POS] - lo[POS]) / (2 * eps), mid[VEL], atol=1e-6)
        np.testing.assert_allclose((hi[VEL] - lo[VEL]) / (2 * eps), mid[ACC], atol=1e-4)


def test_a_change_after_the_planned_touchdown_keeps_the_path_at_its_end():
    """A new touchdown time set when the foot is already late (phase > 1): no division by zero;
    the phase stays 1 (the foot at the target, at rest horizontally) until the new touchdown,
    then the foot descends at the late speed."""
    clock = SwingClock(0.2)
    assert clock.phase(0.25) > 1.0
    clock.set_duration(0.25, 0.35)
    assert clock.phase(0.25) == 1.0 and clock.phase(0.3) == 1.0
    ref = clock.reference(START, TARGET, 0.3, H, 0.2, 0.1)
    assert np.all(np.isfinite(ref))
    np.testing.assert_allclose(ref[POS], TARGET, atol=1e-15)
    np.testing.assert_allclose(ref[VEL][:2], 0.0, atol=1e-12)
    late = clock.reference(START, TARGET, 0.4, H, 0.2, 0.1)
    np.testing.assert_allclose(late[POS], TARGET - [0.0, 0.0, 0.1 * 0.05], atol=1e-15)
    np.testing.assert_allclose(late[VEL], [0.0, 0.0, -0.1], atol=1e-15)
