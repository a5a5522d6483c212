"""The steps before a fall, in one paired cell of the timing-aware study (issue 17: the heavy legs'
extra falls): what the arm and the fixed-timing filter were doing in their last steps.

    python -m experiments.timing_fall_steps --cell runs/study17/heavy/heavy/dmax_0.2_alpha_0.99 \\
        --arm aware_through --out results/timing_aware/fall_steps

Groups of steps (medians over the steps of the group):

* ``arm, falls only with the arm``: the arm's last ``LAST`` steps of the trials that fall with the
  arm but not with the fixed filter; ``arm, earlier steps``: the same trials' steps before their
  last ``2 LAST``; ``arm, safe trials``: every step of the trials the arm walks safely;
* ``fixed, its falls``: the fixed filter's last ``LAST`` steps of the trials it falls in;
  ``fixed, same trials and steps``: the fixed filter in the arm-only falling trials, at the step
  indices of the arm's last ``LAST`` (the same pushes, but a walk that goes on).

Columns: the step's duration (s; the rescue timing shortens steps), the absolute lateral footstep
(m, from the stance foot; the gait's limits are 0.10 and 0.50), the share of steps with the DTCBF
row active, the share shorter than ``SHORT`` s. Writes ``fall_steps.csv`` and ``report.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from experiments.timing_aware_pilot import load_run
from experiments.timing_aware_study import write_tables
from testbed.runner.cli import UsageError, cli_main

LAST = 3  # steps before the fall
SHORT = 0.25  # s


def _arm_steps(rec: dict, sl: slice) -> dict:
    return {
        "duration": np.asarray(rec["timed_step_duration"], dtype=float)[sl],
        "lateral": np.abs(np.asarray(rec["timed_u_final"], dtype=float).reshape(-1, 2)[sl, 1]),
        "active": np.asarray(rec["timed_active"], dtype=float)[sl],
    }


def _fixed_steps(rec: dict, sl: slice) -> dict:
    return {
        "duration": np.asarray(rec["step_duration"], dtype=float)[sl],
        "lateral": np.abs(np.asarray(rec["u"], dtype=float).reshape(-1, 2)[sl, 1]),
        "active": np.asarray(rec["filter_active"], dtype=float)[sl],
    }


def _row(name: str, trials: int, parts: list[dict]) -> dict:
    cat = {k: np.concatenate([p[k] for p in parts]) if parts else np.zeros(0) for k in parts[0]}
    d = cat["duration"][np.isfinite(cat["duration"])]
    return {
        "group": name,
        "trials": trials,
        "steps": int(d.size),
        "duration_median_s": float(np.median(d)),
        "short_share": float(np.mean(d < SHORT)),
        "lateral_median_m": float(np.nanmedian(cat["lateral"])),
        "active_share": float(np.nanmean(cat["active"])),
    }


def fall_rows(cell: Path, arm: str) -> list[dict]:
    """The groups of the module doc, one row each."""
    _, fixed, _ = load_run(cell / "fixed")
    _, recs, _ = load_run(cell / arm)
    if len(fixed) != len(recs):
        raise UsageError(f"--cell {cell}: the two arms hold different trial counts")
    fell = [r["outcome"] == "fall" for r in recs]
    f_fell = [r["outcome"] == "fall" for r in fixed]
    only = [i for i in range(len(recs)) if fell[i] and not f_fell[i]]
    safe = [i for i in range(len(recs)) if recs[i]["outcome"] == "safe"]
    if not only:
        raise UsageError(f"--cell {cell}: no trial falls with {arm} only")

    def last(n: int) -> slice:
        return slice(max(0, n - LAST), n)

    groups = [
        ("arm, falls only with the arm", only,
         [_arm_steps(recs[i], last(len(recs[i]["timed_r"]))) for i in only]),
        ("arm, earlier steps", only,
         [_arm_steps(recs[i], slice(0, max(0, len(recs[i]["timed_r"]) - 2 * LAST)))
          for i in only]),
        ("arm, safe trials", safe, [_arm_steps(recs[i], slice(None)) for i in safe]),
        ("fixed, its falls", [i for i in range(len(fixed)) if f_fell[i]],
         [_fixed_steps(fixed[i], last(len(fixed[i]["step_duration"])))
          for i in range(len(fixed)) if f_fell[i]]),
        ("fixed, same trials and steps", only,
         [_fixed_steps(fixed[i], last(len(recs[i]["timed_r"]))) for i in only]),
    ]  # fmt: skip
    return [_row(name, len(idx), parts) for name, idx, parts in groups if parts]


def report(rows: list[dict], cell: Path, arm: str) -> str:
    lines = [
        f"# The steps before a fall: `{arm}` against the fixed-timing filter",
        "",
        f"Cell `{cell.as_posix()}`; medians over the steps of each group "
        f"(experiments/timing_fall_steps.py). Last steps: {LAST}; short: < {SHORT} s.",
        "",
        "| group | trials | steps | duration median, s | short share | lateral footstep median, "
        "m | row active share |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['group']} | {r['trials']} | {r['steps']} | {r['duration_median_s']:.3f} | "
        f"{r['short_share']:.2f} | {r['lateral_median_m']:.3f} | {r['active_share']:.2f} |"
        for r in rows
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.timing_fall_steps")
    p.add_argument("--cell", required=True, type=Path, help="a cell folder with fixed/ and ARM/")
    p.add_argument("--arm", default="aware_through", help="the arm's folder name")
    p.add_argument("--out", required=True, type=Path)
    args = p.parse_args(argv)
    for sub in ("fixed", args.arm):
        if not (args.cell / sub / "trials.jsonl").is_file():
            raise UsageError(f"--cell {args.cell}: no {sub}/trials.jsonl")
    rows = fall_rows(args.cell, args.arm)
    text = report(rows, args.cell, args.arm)
    write_tables(args.out, "fall_steps.csv", rows, text)
    print(text)
    return 0


if __name__ == "__main__":
    cli_main(main)
