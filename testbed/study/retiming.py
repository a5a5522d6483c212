"""Steps that timing adaptation re-timed: their share and the residual h - h_hat on them, also with
the HLIP map over each step's measured duration instead of the nominal T_SSP (the transfer study's
finding that the fixed-timing assumption is what breaks at large pushes)."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from controllers import hlip
from controllers.dtcbf import CircleObstacle
from testbed.study.prediction import expected_h
from testbed.study.scenario import SCENARIO


class ResidualStats(NamedTuple):
    """Residual ``h - h_hat`` statistics over a set of steps."""

    n: int  # steps
    mean: float  # m (nan with fewer than 2 steps)
    sd: float  # sample standard deviation, m (nan with fewer than 2 steps)

    @classmethod
    def of(cls, x: np.ndarray) -> ResidualStats:
        """The statistics of the residuals ``x`` (m)."""
        return cls(
            n=int(x.size),
            mean=float(x.mean()) if x.size >= 2 else math.nan,
            sd=float(x.std(ddof=1)) if x.size >= 2 else math.nan,
        )

    def to_dict(self) -> dict:
        return {"n": self.n, "mean": self.mean, "sd": self.sd}


@dataclasses.dataclass(frozen=True)
class TimingResiduals:
    """The residual on the steps timing adaptation shortened (``retimed``) and on the others
    (``fixed``); ``*_measured``: with the HLIP map over each step's measured duration (None when
    not computed)."""

    share: float  # share of re-timed steps (nan: no steps)
    retimed: ResidualStats
    fixed: ResidualStats
    retimed_measured: ResidualStats | None = None
    fixed_measured: ResidualStats | None = None

    def to_dict(self) -> dict:
        """As ``results.json`` stores it (``residual_by_timing``)."""
        out = {"share": self.share}
        for name in ("retimed", "fixed"):
            out[name] = getattr(self, name).to_dict()
            measured = getattr(self, f"{name}_measured")
            if measured is not None:
                out[f"{name}_measured"] = measured.to_dict()
        return out


def is_timed(record: dict) -> bool:
    """Whether ``record`` is a timing-aware trial's (`testbed.study.timed_record`: ``h`` at the
    sampling instants)."""
    return "timed_elapsed" in record


def retimed_fraction(records: list[dict]) -> float:
    """Share of the full body's steps that timing adaptation shortened (nan if no record has
    steps)."""
    flags = [np.asarray(r["retimed"], dtype=bool) for r in records if "retimed" in r]
    flags = [f for f in flags if f.size]
    return float(np.mean(np.concatenate(flags))) if flags else math.nan


def residual_measured_duration(record: dict, dmax: float, config) -> np.ndarray:
    """``h_k+1 - h_hat_k+1`` with each step's HLIP map over its measured duration instead of
    ``T_SSP``.

    The recorded ``residual`` takes every step at the nominal ``config.t_ssp``; here step ``k``
    (from ``x_k``, footstep ``u_k``) uses ``step_duration[k]``, the same push model (the position
    image over ``T_SSP``) and the same ``h_hat`` otherwise. Entry 0 (the start-up, not an HLIP step)
    and steps without a footstep are nan, and so is every entry of a record without the states,
    footsteps, durations and obstacle this needs. ``config``: the gait's
    `controllers.hlip.HlipConfig`.
    """

    out = np.full(len(record["residual"]), np.nan)
    if not all(key in record for key in ("x", "u", "step_duration", "obstacle", "h")):
        return out
    if is_timed(record):  # h at the sampling instants: not the pre-impact map's samples
        return out
    x, u = np.asarray(record["x"], dtype=float), np.asarray(record["u"], dtype=float)
    dur = np.asarray(record["step_duration"], dtype=float)
    n = min(len(u), len(dur), len(x) - 1)
    if n < 2:
        return out
    x, u, dur = x[1:n], u[1:n], dur[1:n]
    e = hlip.lip_flow(config.lam, dur)  # (n - 1, 2, 2)
    p, c, v = x[:, hlip.P], x[:, hlip.C], x[:, hlip.V]
    c_next = (
        e[:, 0, 0, None] * (c + config.t_dsp * v - u) + e[:, 0, 1, None] * v
    )  # exact HLIP, per axis
    p_next = p - c + u + c_next
    obstacle = CircleObstacle(tuple(record["obstacle"]), SCENARIO.obstacle_radius)
    h_next = np.asarray(record["h"], dtype=float)[2 : n + 1]
    out[1:n] = h_next - expected_h(p_next, obstacle, dmax, config)
    return out


def residual_by_timing(
    records: list[dict], dmax: float | None = None, config=None
) -> TimingResiduals:
    """Residual ``h - h_hat`` statistics on the steps timing adaptation shortened and on the others.

    ``residual[j]`` and ``retimed[j]`` describe the same step (from ``x_j`` to ``x_j+1``, ended by
    impact ``j``); in a timing-aware record (`is_timed`) ``residual[j]`` runs from the sample of
    step ``j - 1`` to the next one, across impact ``j - 1``, so it is paired with ``retimed[j -
    1]`` (``residual[0]``, from the start-up, with none); steps without a finite residual are left
    out. With ``dmax`` and ``config`` (the
    scenario's HlipConfig), also ``retimed_measured`` and ``fixed_measured``: the same with the HLIP
    map over each step's measured duration (`residual_measured_duration`), over the steps that have
    both residuals.
    """
    measured = dmax is not None and config is not None
    res, flag, res_t = [], [], []
    for r in records:
        x, f = np.asarray(r["residual"], dtype=float), np.asarray(r.get("retimed", []), dtype=bool)
        first = 1 if is_timed(r) else 0
        x = x[first:]
        m = min(x.size, f.size)
        res.append(x[:m])
        flag.append(f[:m])
        at_duration = residual_measured_duration(r, dmax, config) if measured else None
        res_t.append(at_duration[first:][:m] if measured else np.full(m, np.nan))
    res = np.concatenate(res) if res else np.zeros(0)
    flag = np.concatenate(flag) if flag else np.zeros(0, dtype=bool)
    res_t = np.concatenate(res_t) if res_t else np.zeros(0)
    keep = np.isfinite(res)
    res, flag, res_t = res[keep], flag[keep], res_t[keep]
    both = np.isfinite(res_t)

    def measured_stats(sel):
        return ResidualStats.of(res_t[sel & both]) if measured else None

    return TimingResiduals(
        share=float(flag.mean()) if flag.size else math.nan,
        retimed=ResidualStats.of(res[flag]),
        fixed=ResidualStats.of(res[~flag]),
        retimed_measured=measured_stats(flag),
        fixed_measured=measured_stats(~flag),
    )
