"""The timing arms' tables of ``docs/results.md`` (experiments.docs_results): the robust and safe
timing arms, the timing-aware pilots, the paired study and its noise budget, each a markdown table
from the stored CSV rows."""

from __future__ import annotations

from pathlib import Path

from experiments.transfer_verdicts import read_rows


def _g(x, digits=3) -> str:
    if x is None or x == "" or (isinstance(x, float) and x != x):
        return "-"
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def timing_table(rows: list[dict], arm: str) -> str:
    lines = [
        f"| variant | dmax | alpha | trials | unsafe: fixed -> {arm} (p) | falls: fixed -> {arm} "
        "(p) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['unsafe_fixed'])} -> {int(r[f'unsafe_{arm}'])} ({_g(r['unsafe_p'], 2)}) | "
            f"{int(r['falls_fixed'])} -> {int(r[f'falls_{arm}'])} ({_g(r['fall_p'], 2)}) |"
        )
    return "\n".join(lines)


def pilots(root: Path) -> list[tuple[str, Path, list[dict]]]:
    """``(title, folder, rows)`` of every stored timing-aware pilot, the title from its summary."""
    out = []
    for path in sorted((root / "results" / "timing_aware").rglob("pilot.csv")):
        summary = path.with_name("summary.md")
        title = summary.read_text().splitlines()[0].lstrip("# ") if summary.is_file() else ""
        out.append((title, path.parent, read_rows(path)))
    return out


def pilot_table(rows: list[dict]) -> str:
    lines = [
        "| arm | trials | unsafe (pre-impact) | falls (McNemar p) | residual mean / sd, mm "
        "(analytic sigma) | filter gap mean / negative p99, mm | footstep change p90, mm |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p = "" if r["arm"] == "fixed" else f" ({_g(r['mcnemar_p_falls'], 2)})"
        lines.append(
            f"| {r['arm']} | {int(r['trials'])} | {int(r['unsafe_pre_impact'])} | "
            f"{int(r['falls'])}{p} | {r['residual_mean_mm']:.1f} / {r['residual_sd_mm']:.1f} "
            f"({r['analytic_sigma_mm']:.1f}) | {r['filter_gap_mean_mm']:.1f} / "
            f"{r['filter_gap_neg_p99_mm']:.0f} | {r['footstep_change_p90_mm']:.0f} |"
        )
    return "\n".join(lines)


def study_table(rows: list[dict]) -> str:
    """The paired timing-aware study (experiments.timing_aware_study), one line per cell."""
    lines = [
        "| variant | dmax | alpha | trials | unsafe: fixed -> arm (twin 95% high) | falls: "
        "fixed -> arm (McNemar p) | residual after last decision: mean / sd, mm (analytic sigma) | "
        "certified: fixed / arm | analytic verdict: fixed / arm |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['unsafe_fixed'])} -> {int(r['unsafe_arm'])} ({_g(r['twin_rate_high'], 2)}) | "
            f"{int(r['falls_fixed'])} -> {int(r['falls_arm'])} ({_g(r['falls_p'], 2)}) | "
            f"{_g(r['residual_final_mean_mm'], 2)} / {_g(r['residual_final_sd_mm'], 3)} "
            f"({r['analytic_sigma_mm']:.1f}) | {r['verdict_fixed']} / {r['verdict_arm']} | "
            f"{r['verdict_analytic_fixed']} / {r['verdict_analytic_arm']} |"
        )
    return "\n".join(lines)


def budget_table(rows: list[dict]) -> str:
    """The noise budget (experiments.timing_noise_budget): residual sd over the analytic sigma."""
    lines = [
        "| variant | dmax | alpha | commit's prediction | after the last decision | less a "
        "placement fit | fixed-timing filter | footstep move after the commit, mm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['commit_sd_ratio']:.2f}x | "
            f"{r['final_sd_ratio']:.2f}x | {r['final_less_placement_sd_ratio']:.2f}x | "
            f"{r['fixed_sd_ratio']:.2f}x | {r['move_median_mm']:.0f} |"
        )
    return "\n".join(lines)
