"""Gains and weights of the whole-body controller's tasks."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class WbcGains:
    """Task natural frequencies (rad/s, critically damped) and weights.

    ``w_com_z_rescue`` (used in re-timed rescue steps) sits above ``w_swing``: in those fast steps
    the swing foot lags its path by 5-9 cm, and with the height weight below the swing weight (100
    vs 300) the QP bought swing tracking by straightening the stance knee, lifting the COM from 0.62
    to 0.78 m within two steps; the pendulum then no longer followed the LIP (0.3 m/s lateral
    residual in one step) and the robot fell where the reduced LIP under the same pushes recovered
    (1/50 falls at dmax 0.25 with 1000 everywhere against 7/50 with 100). Normal steps keep 100:
    1000 there costs sagittal fidelity in forward walking (RMS c 0.85 -> 1.15 cm at 0.3 m/s) and the
    ankle mode's velocity tracking (-0.043 m/s error).
    """

    wn_com: float = 12.0
    wn_torso: float = 20.0
    wn_swing: float = 25.0
    wn_posture: float = 8.0
    foot_drift_damping: float = 20.0  # 1/s, stance-foot velocity feedback in the no-slip rows
    w_com_xy: float = 30.0  # centre of pressure held: the pendulum's acceleration is only a guide
    w_com_xy_ankle: float = (
        3000.0  # centre of pressure free: the ankle makes the COM follow the LIP
    )
    w_com_xy_startup: float = 10.0  # the initial double support's COM path
    w_com_z: float = 100.0
    w_com_z_rescue: float = 1000.0  # in re-timed steps: above the swing task (see the class note)
    w_torso: float = 30.0
    w_swing: float = 300.0
    w_posture: float = 0.001
    mu: float = 0.6  # friction pyramid coefficient in the QP (inner approximation of mu = 1)
    limit_margin: float = 0.05  # soft joint limits: the model's range shrunk by this, rad
    knee_min: float = 0.35  # soft lower knee limit: keeps the stance leg off its singularity, rad
    limit_horizon: float = 0.1  # joint-limit avoidance horizon, s


def pd(wn: float) -> tuple[float, float]:
    """Critically damped PD gains ``(kp, kd)`` (1/s^2, 1/s) of natural frequency ``wn`` (rad/s)."""
    return wn * wn, 2.0 * wn
