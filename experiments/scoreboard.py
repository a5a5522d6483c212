"""Issue 17's evidence targets, counted for every stored paired study of a timing-aware arm: how
many of the study's cells meet each one.

    python -m experiments.scoreboard [--out results/timing_aware/scoreboard]

Reads ``results/timing_aware/<folder>/study.csv`` of every study `experiments.docs_registry`
lists (`experiments.timing_aware_study` wrote them, one row per cell). The targets, per cell, as
the issue states them: unsafe at most the reduced-order twin's 95% upper limit; falls not
significantly more than the fixed-timing filter's (McNemar, paired); the step targets of
`experiments.docs_timing_tables.step_targets` (residual mean, sd, delta, the realized condition,
the audit); and the certified bound's verdict ``holds`` (below 0.5, and tested). A study's
fixed-timing trials are the ones it was paired with: studies run in other checkouts re-ran them,
so their fixed columns need not agree to the trial. Writes ``scoreboard.csv`` (one row per study
and cell group), ``cells.csv`` (each arm's targets met per cell), ``fixed_trials.csv`` (the
fixed-timing filter's counts in each study sharing a cell), ``report.md`` and ``scoreboard.png``
(cells met / cells run).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.docs_registry import STUDIES
from experiments.docs_timing_tables import step_targets
from experiments.state_study import is_true
from experiments.timing_aware_study import pooled, sort_cells, write_tables
from experiments.transfer_verdicts import read_rows
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main

ROOT = Path(__file__).resolve().parents[1]
TARGETS = (  # (column, heading): the evidence targets, in its order
    ("unsafe", "unsafe <= twin's upper"),
    ("falls", "falls not more"),
    ("mean", "residual mean within 1.5 mm"),
    ("sd", "residual sd within 1.2x"),
    ("delta", "delta within 2x"),
    ("realized", "realized condition"),
    ("audit", "audit <= 5%"),
    ("certified", "certified holds"),
)
GROUPS = (  # the cells (dmax 0.2 and 0.3), and the low-push cells it adds
    ("dmax 0.2/0.3", lambda r: r["dmax"] >= 0.2),
    ("dmax 0.05", lambda r: r["dmax"] < 0.2),
)


def stored_studies(root: Path) -> list[tuple[str, str, list[dict]]]:
    """``(folder, arm, rows)`` of every study `experiments.docs_registry` lists whose
    ``results/timing_aware/<folder>/study.csv`` is stored, read once."""
    out = []
    for folder, arm, _ in STUDIES:
        path = root / "results" / "timing_aware" / folder / "study.csv"
        if path.is_file():
            out.append((folder, arm, read_rows(path)))
    return out


def met(rows: list[dict]) -> dict[str, list[bool]]:
    """Per target (`TARGETS`' columns): met or not in each cell (a study.csv row)."""
    steps = list(step_targets(rows).values())
    return {
        "unsafe": [is_true(r["unsafe_target_met"]) for r in rows],
        "falls": [is_true(r["falls_target_met"]) for r in rows],
        **{key: ok for (key, _), ok in zip(TARGETS[2:7], steps)},
        "certified": [r["verdict_arm"] == "holds" for r in rows],
    }


def study_rows(studies: list[tuple[str, str, list[dict]]]) -> list[dict]:
    """One row per stored study (`stored_studies`) and cell group: the cells, the pooled counts,
    each target's cells met."""
    out = []
    for folder, arm, rows in studies:
        for group, keep in GROUPS:
            cells = [r for r in rows if keep(r)]
            if not cells:
                continue
            total = pooled(cells)
            row = {"study": folder, "arm": arm, "cells": group, "n_cells": len(cells)}
            row |= {k: total[k] for k in ("unsafe_fixed", "unsafe_arm", "falls_fixed")}
            row |= {"falls_arm": total["falls_arm"], "falls_p": total["falls_p"]}
            row |= {f"{k}_met": sum(v) for k, v in met(cells).items()}
            out.append(row)
    return out


def cell_rows(studies: list[tuple[str, str, list[dict]]]) -> list[dict]:
    """Per cell: each arm's number of `TARGETS` met there (the arm's studies pooled, a cell in
    two of its studies counted once, the first listed), and the targets no arm meets."""
    per: dict[tuple, dict[str, dict[str, bool]]] = {}
    for _, arm, rows in studies:
        for r, ok in zip(rows, zip(*met(rows).values()) if rows else []):
            key = (r["variant"], r["dmax"], r["alpha"])
            per.setdefault(key, {}).setdefault(arm, dict(zip([k for k, _ in TARGETS], ok)))
    arms = list(dict.fromkeys(arm for _, arm, _ in STUDIES))
    out = []
    for (variant, dmax, alpha), by_arm in per.items():
        row = {"variant": variant, "dmax": dmax, "alpha": alpha}
        row |= {arm: sum(by_arm[arm].values()) if arm in by_arm else "" for arm in arms}
        row["met_by_none"] = ", ".join(
            k for k, _ in TARGETS if not any(t[k] for t in by_arm.values())
        )
        out.append(row)
    return sort_cells(out)


def cell_table(rows: list[dict]) -> str:
    arms = [k for k in rows[0] if k not in ("variant", "dmax", "alpha", "met_by_none")]
    lines = [
        "| variant | dmax | alpha | " + " | ".join(f"`{a}`" for a in arms) + " | met by no arm |",
        "|---|---|---|" + "---|" * (len(arms) + 1),
    ]
    for r in rows:
        n = " | ".join("-" if r[a] in ("", None) else str(int(r[a])) for a in arms)
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {n} | {r['met_by_none']} |"
        )
    return "\n".join(lines)


def fixed_rows(studies: list[tuple[str, str, list[dict]]]) -> list[dict]:
    """Per cell run by more than one stored study: the fixed-timing filter's unsafe and fall
    counts in each, grouped by value (trial i has the same seed in all; studies run in other
    checkouts re-ran the filter, so a difference is the software's, not the pushes')."""
    seen: dict[tuple, dict[tuple, list[str]]] = {}
    for folder, _, rows in studies:
        for r in rows:
            key = (r["variant"], r["dmax"], r["alpha"])
            value = (int(r["trials"]), int(r["unsafe_fixed"]), int(r["falls_fixed"]))
            seen.setdefault(key, {}).setdefault(value, []).append(folder)
    out = []
    for (variant, dmax, alpha), values in seen.items():
        if sum(len(v) for v in values.values()) < 2:
            continue
        groups = sorted(values.items(), key=lambda kv: -len(kv[1]))
        out.append(
            {
                "variant": variant,
                "dmax": dmax,
                "alpha": alpha,
                "studies": sum(len(v) for v in values.values()),
                "agree": len(values) == 1,
                "counts": "; ".join(
                    f"{n} trials: {u} unsafe, {f} falls ({', '.join(names)})"
                    for (n, u, f), names in groups
                ),
            }
        )
    return sort_cells(out)


def fixed_table(rows: list[dict]) -> str:
    lines = [
        "| variant | dmax | alpha | studies | the same counts | fixed-timing filter: counts "
        "(studies) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        agree = "yes" if r["agree"] in (True, "True") else "**no**"
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['studies'])} | {agree} "
            f"| {r['counts']} |"
        )
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    head = " | ".join(h for _, h in TARGETS)
    lines = [
        f"| arm | study | cells | unsafe: fixed -> arm | falls: fixed -> arm (pooled p) | {head} |",
        "|---|---|---|---|---|" + "---|" * len(TARGETS),
    ]
    for r in rows:
        n = int(r["n_cells"])
        counts = " | ".join(f"{int(r[f'{k}_met'])} / {n}" for k, _ in TARGETS)
        lines.append(
            f"| `{r['arm']}` | {r['study']} | {r['cells']} | {int(r['unsafe_fixed'])} -> "
            f"{int(r['unsafe_arm'])} | {int(r['falls_fixed'])} -> {int(r['falls_arm'])} "
            f"({float(r['falls_p']):.2g}) | {counts} |"
        )
    return "\n".join(lines)


def report(rows: list[dict], fixed: list[dict], cells: list[dict]) -> str:
    return "\n".join(
        [
            "# Issue 17's targets in every paired study of a timing-aware arm",
            "",
            "Cells meeting each target / cells the study ran (its `study.csv`; "
            "`python -m experiments.scoreboard`). The issue's evidence is the 16 cells at dmax "
            "0.2 and 0.3; at dmax 0.05 it asks for the realized condition and the audit. "
            "`certified holds`: the certified bound below 0.5 and its verdict `holds`. Each "
            "study's fixed-timing counts are those of the trials it was paired with.",
            "",
            table(rows),
            "",
            f"## Targets met (of {len(TARGETS)}) per cell and arm",
            "",
            "`-`: the arm was not run in the cell. The last column names the targets no arm "
            "meets there.",
            "",
            cell_table(cells),
            "",
            "## The fixed-timing filter's trials in the studies that share a cell",
            "",
            "The same seeds in every study. Studies run in one checkout share the filter's "
            "trials; a study run in another re-ran them, and where the counts differ the walks "
            "did (a falling walk is chaotic: the run records its software, "
            "`testbed.runner.environment`). Each arm is compared with the trials it was run "
            "beside.",
            "",
            fixed_table(fixed) if fixed else "No cell is in more than one study.",
        ]
    )


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    share = np.array([[r[f"{k}_met"] / r["n_cells"] for k, _ in TARGETS] for r in rows])
    fig, ax = plt.subplots(figsize=(10, 0.42 * len(rows) + 2.2))
    ax.imshow(share, cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    for i, r in enumerate(rows):
        for j, (k, _) in enumerate(TARGETS):
            ax.text(j, i, f"{r[f'{k}_met']}/{r['n_cells']}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(TARGETS)), [h for _, h in TARGETS], rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [f"{r['arm']} ({r['cells']})" for r in rows], fontsize=8)
    ax.set_title("Issue 17's targets: cells met / cells run (green: all)")
    fig.tight_layout()
    path = out / "scoreboard.png"
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(prog="python -m experiments.scoreboard", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="results/timing_aware/scoreboard", help="output folder")
    p.add_argument("--root", default=str(ROOT), help="the project folder holding results/")
    args = p.parse_args(argv)
    studies = stored_studies(Path(args.root))
    if not studies:
        raise UsageError(f"--root {args.root}: no results/timing_aware/<study>/study.csv found")
    out = Path(args.out)
    rows, fixed, cells = study_rows(studies), fixed_rows(studies), cell_rows(studies)
    text = report(rows, fixed, cells)
    write_tables(out, "scoreboard.csv", rows, text)
    write_tables(out, "cells.csv", cells, text)
    if fixed:
        write_tables(out, "fixed_trials.csv", fixed, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
