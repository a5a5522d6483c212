"""experiments.angular_momentum: the HLIP's response to an angular-momentum change against an
integration of the forced LIP ODE, the re-walk against the records, and bad input."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from experiments import angular_momentum, timing_aware_study
from tests.quick_study import quick_study

W, M, Z0 = 3.9, 30.0, 0.64


def _dl(t):  # an angular momentum change about the COM (x, y), kg m^2/s, zero at t = 0
    return np.stack([0.8 * np.sin(9.0 * t) ** 2, -1.5 * (1.0 - np.cos(7.0 * t))], axis=-1)


def _dl_rate(t):
    return np.stack([0.8 * 9.0 * np.sin(18.0 * t), -1.5 * 7.0 * np.sin(7.0 * t)], axis=-1)


def test_response_is_the_forced_lip_integrated():
    """``c'' = w^2 c - L'_y / (m z0)`` in x and ``+ L'_x / (m z0)`` in y, from rest on the flow."""
    t1 = 0.4

    def rhs(t, y):
        rate = _dl_rate(t)
        u = np.array([-rate[1], rate[0]]) / (M * Z0)
        return np.concatenate([y[2:], W * W * y[:2] + u])

    sol = solve_ivp(rhs, (0.0, t1), np.zeros(4), rtol=1e-11, atol=1e-13)
    t = np.linspace(0.0, t1, 20001)
    dc, dv = angular_momentum.lip_response(t, _dl(t), t1, W, M, Z0)
    np.testing.assert_allclose(dc, sol.y[:2, -1], atol=1e-9)
    np.testing.assert_allclose(dv, sol.y[2:, -1], atol=1e-8)


def test_no_change_no_response():
    t = np.linspace(0.0, 0.3, 31)
    dc, dv = angular_momentum.lip_response(t, np.zeros((31, 2)), 0.3, W, M, Z0)
    assert np.all(dc == 0) and np.all(dv == 0)


@pytest.mark.slow
def test_the_rewalk_is_the_records(tmp_path_factory, tmp_path):
    out = quick_study(tmp_path_factory.mktemp("angmom"), "aware_landing")
    (cell,) = timing_aware_study.cells(out, "aware_landing")
    res = tmp_path / "res"
    argv = ["--cells", str(cell), "--trials", "2", "--out", str(res)]
    assert angular_momentum.main(argv) == 0
    (row,) = list(csv.DictReader(open(res / "angular_momentum.csv")))
    assert int(row["steps"]) > 0
    mean, part = float(row["residual_mean_mm"]), float(row["angular_part_mean_mm"])
    assert float(row["without_mean_mm"]) == pytest.approx(mean - part, abs=1e-9)
    assert (res / "angular_momentum.png").stat().st_size > 0
