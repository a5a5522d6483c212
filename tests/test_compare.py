"""Aggregation helpers of testbed.compare against values computed directly."""

import math

import numpy as np

from testbed.compare import residual_by_timing


def test_residual_by_timing_splits_steps_by_their_own_flag():
    rng = np.random.default_rng(3)
    records = []
    for n in (7, 12, 3):
        res = rng.normal(size=n)
        res[1] = np.nan  # a step without a prediction is left out
        records.append({"residual": res.tolist(), "retimed": (rng.random(n + 1) < 0.4).tolist()})  # a longer flag list
    records.append({"residual": [0.5, -0.25], "retimed": []})  # no flags: no steps of it are paired
    res = np.concatenate([np.asarray(r["residual"])[:len(r["retimed"])] for r in records])
    flags = np.concatenate([np.asarray(r["retimed"][:len(r["residual"])], dtype=bool) for r in records])
    keep = np.isfinite(res)
    out = residual_by_timing(records)
    assert math.isclose(out["share"], flags[keep].mean())
    for name, sel in (("retimed", flags & keep), ("fixed", ~flags & keep)):
        x = res[sel]
        assert out[name]["n"] == x.size
        assert math.isclose(out[name]["mean"], x.mean()) and math.isclose(out[name]["sd"], x.std(ddof=1))


def test_residual_by_timing_with_too_few_steps():
    out = residual_by_timing([{"residual": [0.1, 0.2, 0.3], "retimed": [False, True, False]}])
    assert out["retimed"]["n"] == 1 and math.isnan(out["retimed"]["mean"]) and math.isnan(out["retimed"]["sd"])
    assert out["fixed"]["n"] == 2 and math.isclose(out["fixed"]["mean"], 0.2)
    assert math.isnan(residual_by_timing([])["share"])
