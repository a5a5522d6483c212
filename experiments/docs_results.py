"""``docs/results.md`` and the README's results table, generated from the stored results.

    python -m experiments.docs_results [--check]

Reads ``results/transfer/transfer.csv``, ``results/coverage/coverage.csv``,
``results/certified/certified.csv``, ``results/robust_timing/{robust,safe}_timing.csv``, the
timing-aware pilots' ``results/timing_aware/**/pilot.csv`` (each titled by its ``summary.md``)
and study ``results/timing_aware/study/study.csv``; writes ``docs/results.md`` (tables first, a
link to each study's own report) and rewrites the block between ``<!-- results:begin -->`` and
``<!-- results:end -->`` in README.md. ``--check`` writes nothing and exits 1 if either file is
not what the stored results give (CI runs it, so no number in them is typed by hand).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from experiments.centroidal_terms import table as centroidal_table
from experiments.docs_timing_tables import (
    angular_table,
    arm_line,
    budget_table,
    filtration_table,
    landing_pilot_table,
    landing_table,
    low_line,
    pilot_table,
    pilots,
    study_table,
    swing_table,
    timing_table,
    touchdown_study_table,
    touchdown_table,
)
from experiments.timing_aware_study import pooled
from experiments.transfer_verdicts import KINDS, counts_table, holds_table, read_rows
from testbed.runner.atomic import write_text_atomic
from testbed.runner.cli import ArgumentParser

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
STUDIES = (  # the paired timing-aware studies: (results/timing_aware/ folder, arm, cells)
    ("study", "aware_through", "the issue's cells"),
    ("study_005", "aware_through", "dmax 0.05"),
    ("study_compensate", "aware_compensate", "the issue's cells and two at dmax 0.05"),
    ("study_replan", "aware_replan", "dmax 0.2, and the ankle strategy at 0.3"),
    ("study_landing", "aware_landing", "the issue's cells"),
    ("study_ontime", "aware_ontime", "the issue's cells"),
    ("study_ontime_005", "aware_ontime", "dmax 0.05"),
)
LOW = (("study_005", "aware_through"), ("study_ontime_005", "aware_ontime"))  # dmax 0.05 lines
# studies with a README line of targets met
LINED = ("study_compensate", "study_replan", "study_landing", "study_ontime")
TIMING_TABLES = (  # results/timing_aware/ folder, its CSV, the section title, the table
    (
        "filtration",
        "filtration.csv",
        "The timing-aware arm's statistics by filtration (issue 17; {link})",
        filtration_table,
    ),
    (
        "swing_replan",
        "swing.csv",
        "The swing path moved at once against re-planned (issue 17; {link})",
        swing_table,
    ),
    (
        "landing",
        "landing.csv",
        "Where the swing foot lands: h_hat at the commanded footstep against the predicted "
        "landing (issue 17; {link})",
        landing_table,
    ),
    (
        "landing",
        "landing_pilots.csv",
        "Pilots: the swing made to land where the filter asks (unsafe / falls, McNemar p against "
        "`aware_compensate`; issue 17; {link})",
        landing_pilot_table,
    ),
    (
        "touchdown_timing",
        "touchdown.csv",
        "When the foot lands against when the last decision planned it (issue 17; {link})",
        touchdown_table,
    ),
    (
        "touchdown_study",
        "touchdown_study.csv",
        "The certificate with the touchdown-time model: h_hat at the planned against the "
        "predicted touchdown (issue 17; {link})",
        touchdown_study_table,
    ),
    (
        "angular_momentum",
        "angular_momentum.csv",
        "The residual's part from the robot's angular momentum about the COM (issue 17; {link})",
        angular_table,
    ),
    (
        "centroidal_terms",
        "centroidal_terms.csv",
        "The residual by the LIP's assumptions: the centre of pressure, the COM height, the "
        "vertical force and the angular momentum (issue 17; {link})",
        centroidal_table,
    ),
    (
        "noise_budget",
        "budget.csv",
        "Where the timing-aware arm's residual comes from ({link})",
        budget_table,
    ),
)


def _rows(path: Path) -> list[dict]:
    return read_rows(path) if path.is_file() else []


def _g(x, digits=3) -> str:
    if x is None or x == "" or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def coverage_table(rows: list[dict]) -> str:
    lines = [
        "| process | cell | truth | coverage: certified / plug-in / analytic | mean certified | "
        "mean plug-in |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['process']} | {r['cell']} | {_g(r['truth'], 3)} | "
            f"{r['cov_certified']:.3f} / {r['cov_plugin']:.3f} / "
            f"{r['cov_analytic']:.3f} | {_g(r['mean_certified'])} | {_g(r['mean_plugin'])} |"
        )
    return "\n".join(lines)


def certified_table(rows: list[dict]) -> str:
    lines = [
        "| run | arm | variant | dmax | alpha | trials | unsafe | audited states x pushes | "
        "certified (Freedman + trial + state) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['arm']} | {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | "
            f"{int(r['trials'])} | "
            f"{int(r['unsafe'])} | {int(r['audit_states'])} x {int(r['audit_pushes'])} | "
            f"{_g(r['bound_certified'])} ({_g(r['freedman'])} + {_g(r['trial_mass'])} + "
            f"{_g(r['state_mass'])}) | {r['verdict_certified']} |"
        )
    return "\n".join(lines)


def results_md(root: Path = ROOT) -> str:
    res = root / "results"
    transfer = _rows(res / "transfer" / "transfer.csv")
    parts = [
        "# Results",
        "",
        "Generated by `python -m experiments.docs_results` from the files in `results/`; each "
        "study's own report has the details. Verdicts: docs/certified-bound.md, section 7.",
        "",
    ]
    if transfer:
        n = sum(int(r["trials"]) for r in transfer)
        parts += [
            f"## Transfer study: {len(transfer)} cells, {n} trials ([report](../results/transfer/"
            "report.md), [verdicts](../results/transfer/verdicts.md))",
            "",
            counts_table(transfer),
            "",
            "Cells where the analytic bound holds, with its tightness (bound / unsafe rate):",
            "",
            holds_table(transfer, "analytic"),
            "",
        ]
    coverage = _rows(res / "coverage" / "coverage.csv")
    if coverage:
        parts += [
            "## Coverage on processes with a known truth ([report](../results/coverage/report.md))",
            "",
            coverage_table(coverage),
            "",
        ]
    certified = _rows(res / "certified" / "certified.csv")
    if certified:
        parts += [
            "## The certified bound on full-body cells ([report](../results/certified/report.md))",
            "",
            certified_table(certified),
            "",
        ]
    for arm, name in (("robust", "robust_timing"), ("safe", "safe_timing")):
        rows = _rows(res / "robust_timing" / f"{name}.csv")
        if rows:
            parts += [
                f"## Timing arm `{arm}` against the fixed-timing filter, paired (McNemar) "
                f"([report](../results/robust_timing/{arm}_report.md))",
                "",
                timing_table(rows, arm),
                "",
            ]
    for folder, arm, what in STUDIES:
        study = _rows(res / "timing_aware" / folder / "study.csv")
        if study:
            parts += [
                f"## Timing-aware arm `{arm}` against the fixed-timing filter, paired, "
                f"{what} (issue 17; [report](../results/timing_aware/{folder}/report.md))",
                "",
                study_table(study),
                "",
            ]
    for folder, csv_name, title, table in TIMING_TABLES:
        rows = _rows(res / "timing_aware" / folder / csv_name)
        if rows:
            link = f"[report](../results/timing_aware/{folder}/report.md)"
            parts += [f"## {title.format(link=link)}", "", table(rows), ""]
    stored_pilots = pilots(root)
    if stored_pilots:
        parts += [
            "## Timing-aware arms (issue 17), paired pilots ([design](timing-aware.md), "
            "[diagnosis](timing-aware-pilots.md))",
            "",
        ]
        for title, folder, rows in stored_pilots:
            rel = folder.relative_to(root).as_posix()
            parts += [f"### {title} ([summary](../{rel}/summary.md))", "", pilot_table(rows), ""]
    return "\n".join(parts)


def _counts(rows: list[dict], kind: str) -> str:
    """``analytic: 4 hold, 0 violated, 3 untestable, 9 vacuous``."""
    got = [r[f"verdict_{kind}"] for r in rows]
    if got.count("not computed") == len(got):
        return f"{kind}: not computed"
    text = (
        f"{kind}: {got.count('holds')} hold, {got.count('violated')} violated, "
        f"{got.count('untestable')} untestable, {got.count('vacuous')} vacuous"
    )
    floor = sum(r.get("certified_from") == "design floor" for r in rows)
    if kind == "certified" and floor:
        text += f" ({floor} by the design's floor)"
    return text


def _tightness(rows: list[dict]) -> str:
    """Bound / rate in the cells where the analytic bound holds: the range with failures, and
    without."""
    held = [r for r in rows if r["verdict_analytic"] == "holds"]
    seen = np.array([r["tightness_analytic"] for r in held if r["unsafe"] > 0])
    none = np.array([r["tightness_low_analytic"] for r in held if r["unsafe"] == 0])
    text = (
        f"{seen.size} cells with unsafe trials: {seen.min():.2g}x to {seen.max():.3g}x the rate "
        f"(median {np.median(seen):.3g}x)"
        if seen.size
        else "no cell with unsafe trials"
    )
    if none.size:
        text += f"; {none.size} cells without: >= {none.min():.3g}x (the lower end of the interval)"
    return text


def readme_block(root: Path = ROOT) -> str:
    """The README's headline table: one line per study, numbers from the stored results."""
    res = root / "results"
    lines = ["| study | result | details |", "|---|---|---|"]
    transfer = _rows(res / "transfer" / "transfer.csv")
    if transfer:
        for variant in dict.fromkeys(r["variant"] for r in transfer):
            mine = [r for r in transfer if r["variant"] == variant]
            text = "; ".join(_counts(mine, k) for k in KINDS)
            lines.append(
                f"| transfer, {variant}: {len(mine)} cells x {int(mine[0]['trials'])} trials | "
                f"{text} | [verdicts](results/transfer/verdicts.md) |"
            )
        lines.append(
            f"| transfer, tightness where the analytic bound holds | {_tightness(transfer)} | "
            "[verdicts](results/transfer/verdicts.md) |"
        )
    coverage = _rows(res / "coverage" / "coverage.csv")
    if coverage:
        cert = min(r["cov_certified"] for r in coverage)
        under = [
            f"{r['process']} {r['cell']} ({r['cov_plugin']:.2f})"
            for r in coverage
            if r["cov_plugin"] < 0.95
        ]
        lines.append(
            f"| coverage, {len(coverage)} known-truth cells | certified bound covers the truth in "
            f">= {cert:.2f} of replications everywhere; plug-in under-covers in "
            f"{', '.join(under) or 'none'} | [report](results/coverage/report.md) |"
        )
    certified = _rows(res / "certified" / "certified.csv")
    for r in certified:
        lines.append(
            f"| certified, {r['arm']} filter, {r['variant']} ({r['dmax']:g}, {r['alpha']:g}), "
            + ("the run's first " if "(first" in r["run"] else "")
            + f"{int(r['trials'])} "
            f"trials, {int(r['audit_states'])} x {int(r['audit_pushes'])} audit | "
            f"{_g(r['bound_certified'])} ({r['verdict_certified']}) | "
            "[report](results/certified/report.md) |"
        )
    by_title: dict[str, list[dict]] = {}
    for title, _, rows in pilots(root):
        if "alpha 0.01" not in title:  # the controls are in docs/results.md
            by_title.setdefault(title, []).extend(rows)
    for title, rows in by_title.items():
        fixed = sorted({int(r["falls"]) for r in rows if r["arm"] == "fixed"})
        arms = ", ".join(f"{r['arm']} {int(r['falls'])}" for r in rows if r["arm"] != "fixed")
        lines.append(
            f"| timing-aware pilots (#17): {title.split(': ', 1)[-1]} | falls: fixed-timing "
            f"filter {' / '.join(map(str, fixed))}; {arms} | "
            "[pilots](docs/timing-aware-pilots.md) |"
        )
    study = _rows(res / "timing_aware" / "study" / "study.csv")
    if study:
        met_u = sum(r["unsafe_target_met"] == "True" for r in study)
        met_f = sum(r["falls_target_met"] == "True" for r in study)
        total = pooled(study)
        lines.append(
            f"| timing-aware arm `aware_through` (#17), {len(study)} cells x "
            f"{int(study[0]['trials'])} paired trials | unsafe {total['unsafe_fixed']} -> "
            f"{total['unsafe_arm']}, falls {total['falls_fixed']} -> "
            f"{total['falls_arm']} (fixed -> arm; pooled McNemar p {total['falls_p']:.2g}); "
            f"unsafe within the twin's 95% upper limit in {met_u} cells, falls not significantly "
            f"more in {met_f}; "
            f"verdicts of the arm: {_counts(study, 'arm').replace('arm:', 'certified')}, "
            f"{_counts(study, 'analytic_arm').replace('analytic_arm:', 'analytic')} | "
            "[report](results/timing_aware/study/report.md) |"
        )
    for folder, arm in LOW:
        low = _rows(res / "timing_aware" / folder / "study.csv")
        if low:
            lines.append(low_line(low, arm, folder))
    for folder, arm, _ in STUDIES:
        rows = _rows(res / "timing_aware" / folder / "study.csv") if folder in LINED else []
        if rows:
            lines.append(arm_line(rows, arm, folder))
    budget = _rows(res / "timing_aware" / "noise_budget" / "budget.csv")
    if budget:
        commit = [float(r["commit_sd_ratio"]) for r in budget]
        final = [float(r["final_sd_ratio"]) for r in budget]
        fixed = [float(r["fixed_sd_ratio"]) for r in budget]
        lines.append(
            f"| timing-aware residual budget (#17), {len(budget)} cells | residual sd / analytic "
            f"sigma: commit's prediction {min(commit):.1f}-{max(commit):.1f}x, after the last "
            f"decision {min(final):.2f}-{max(final):.2f}x, fixed-timing filter "
            f"{min(fixed):.2f}-{max(fixed):.2f}x | "
            "[report](results/timing_aware/noise_budget/report.md) |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.docs_results", description=__doc__.split("\n")[0]
    )
    p.add_argument(
        "--check", action="store_true", help="exit 1 if docs/results.md or README.md is stale"
    )
    args = p.parse_args(argv)
    readme = (ROOT / "README.md").read_text()
    if BEGIN not in readme or END not in readme:
        print(f"error: README.md has no {BEGIN} ... {END} block", file=sys.stderr)
        return 1
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new_readme = f"{head}{BEGIN}\n{readme_block()}\n{END}{tail}"
    new_results = results_md()
    old_results = (
        (ROOT / "docs" / "results.md").read_text()
        if (ROOT / "docs" / "results.md").exists()
        else ""
    )
    if args.check:
        stale = [
            name
            for name, old, new in (
                ("README.md", readme, new_readme),
                ("docs/results.md", old_results, new_results),
            )
            if old != new
        ]
        if stale:
            print(
                f"error: {', '.join(stale)} out of date: run python -m experiments.docs_results",
                file=sys.stderr,
            )
            return 1
        return 0
    write_text_atomic(ROOT / "docs" / "results.md", new_results)
    write_text_atomic(ROOT / "README.md", new_readme)
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
