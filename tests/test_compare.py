"""Aggregation helpers of testbed.study.compare against values computed directly."""

import math

import numpy as np

from controllers import hlip
from controllers.dtcbf import CircleObstacle
from testbed.study.prediction import expected_h
from testbed.study.retiming import residual_by_timing, residual_measured_duration
from testbed.study.scenario import SCENARIO


def test_residual_by_timing_splits_steps_by_their_own_flag():
    rng = np.random.default_rng(3)
    records = []
    for n in (7, 12, 3):
        res = rng.normal(size=n)
        res[1] = np.nan  # a step without a prediction is left out
        records.append(
            {"residual": res.tolist(), "retimed": (rng.random(n + 1) < 0.4).tolist()}
        )  # a longer flag list
    records.append({"residual": [0.5, -0.25], "retimed": []})  # no flags: no steps of it are paired
    res = np.concatenate([np.asarray(r["residual"])[: len(r["retimed"])] for r in records])
    flags = np.concatenate(
        [np.asarray(r["retimed"][: len(r["residual"])], dtype=bool) for r in records]
    )
    keep = np.isfinite(res)
    out = residual_by_timing(records)
    assert math.isclose(out.share, flags[keep].mean())
    for stats, sel in ((out.retimed, flags & keep), (out.fixed, ~flags & keep)):
        x = res[sel]
        assert stats.n == x.size
        assert math.isclose(stats.mean, x.mean()) and math.isclose(stats.sd, x.std(ddof=1))
    assert out.retimed_measured is None and out.fixed_measured is None
    assert list(out.to_dict()) == ["share", "retimed", "fixed"]
    assert out.to_dict()["fixed"] == {"n": out.fixed.n, "mean": out.fixed.mean, "sd": out.fixed.sd}


def test_residual_by_timing_with_too_few_steps():
    out = residual_by_timing([{"residual": [0.1, 0.2, 0.3], "retimed": [False, True, False]}])
    assert out.retimed.n == 1 and math.isnan(out.retimed.mean) and math.isnan(out.retimed.sd)
    assert out.fixed.n == 2 and math.isclose(out.fixed.mean, 0.2)
    assert math.isnan(residual_by_timing([]).share)


def _record(rng, n, durations):
    """A trial record of n steps with random states, footsteps and measured h (not a walk: a map
    check)."""
    x = np.column_stack(
        [
            rng.normal(0.5, 0.3, (n + 1, 2)),
            rng.normal(0, 0.05, (n + 1, 2)),
            rng.normal(0.1, 0.2, (n + 1, 2)),
        ]
    )
    obstacle = [1.5, 1.0]
    h = np.hypot(x[:, 0] - obstacle[0], x[:, 1] - obstacle[1]) - SCENARIO.obstacle_radius
    u = rng.normal(0, 0.2, (n, 2))
    u[0] = np.nan  # the start-up has no footstep
    return {
        "x": x.tolist(),
        "u": u.tolist(),
        "h": h.tolist(),
        "obstacle": obstacle,
        "residual": [0.0] * n,
        "step_duration": list(durations),
        "retimed": [d < 0.3 for d in durations],
    }


def test_residual_over_the_measured_duration_is_the_exact_hlip_map_of_that_duration():
    rng = np.random.default_rng(5)
    durations = rng.uniform(0.17, 0.36, 9)
    record = _record(rng, 9, durations)
    dmax, base = 0.2, hlip.HlipConfig()
    got = residual_measured_duration(record, dmax, base)
    obstacle = CircleObstacle(tuple(record["obstacle"]), SCENARIO.obstacle_radius)
    assert np.isnan(got[0])
    for k in range(
        1, 9
    ):  # the 6-D model's matrices for that duration, and the recorded h_hat's push mean
        a, b, _ = hlip.planar_matrices(hlip.HlipConfig(t_ssp=float(durations[k])))
        p_next = (a @ np.asarray(record["x"][k]) + b @ np.asarray(record["u"][k]))[hlip.P]
        want = record["h"][k + 1] - expected_h(p_next, obstacle, dmax, base)
        assert math.isclose(got[k], want, rel_tol=0, abs_tol=1e-12)
    split = residual_by_timing([{**record, "residual": got.tolist()}], dmax, base)
    assert split.retimed_measured.n + split.fixed_measured.n == 8
    assert list(split.to_dict()) == [
        "share",
        "retimed",
        "retimed_measured",
        "fixed",
        "fixed_measured",
    ]
    bare = {
        k: v for k, v in record.items() if k != "x"
    }  # e.g. hand-made records: no states, all nan
    assert np.all(np.isnan(residual_measured_duration(bare, dmax, base)))


def test_residual_by_timing_pairs_a_timed_records_residual_with_the_step_it_crosses():
    """In a timing-aware record residual[k] runs from step k-1's sample across impact k-1."""
    res = [9.0, 0.1, 0.2, 0.3, 0.4]  # residual[0]: from the start-up, paired with no step
    flags = [True, False, True, False, False]
    out = residual_by_timing([{"residual": res, "retimed": flags, "timed_elapsed": [0.1] * 5}])
    assert out.retimed.n == 2 and math.isclose(out.retimed.mean, 0.2)  # residual[1], [3]
    assert out.fixed.n == 2 and math.isclose(out.fixed.mean, 0.3)  # residual[2], [4]
    assert math.isclose(out.share, 0.5)
    record = {"residual": res, "x": [[0.0] * 6] * 6, "u": [[0.0, 0.0]] * 5, "h": [1.0] * 6}
    record.update(step_duration=[0.33] * 5, obstacle=[2.0, 0.0], timed_elapsed=[0.1] * 5)
    assert np.all(np.isnan(residual_measured_duration(record, 0.1, SCENARIO.hlip)))
