"""The timing-aware decision's benchmark runs and reports its cost against mj_step."""

from __future__ import annotations

import json

import pytest

from experiments import benchmark_timed_step


def test_benchmark_prints_costs_per_mj_step(capsys):
    assert benchmark_timed_step.main(["--calls", "10"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["mj_step_us"] > 0
    for name in ("choose_step_nominal", "choose_step_binding", "choose_step_infeasible",
                 "choose_step_binding_reach", "choose_step_binding_lag",
                 "redecide_through_acting", "redecide_through_after", "alip_velocity"):  # fmt: skip
        assert out[f"{name}_per_mj_step"] == pytest.approx(
            out[f"{name}_us"] / out["mj_step_us"], rel=0.01, abs=0.01
        )


@pytest.mark.parametrize("calls", ["1", "x"])
def test_bad_calls_is_one_line_and_exit_2(calls, capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark_timed_step.main(["--calls", calls])
    lines = capsys.readouterr().err.splitlines()
    assert exc.value.code == 2
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--calls" in lines[0]
