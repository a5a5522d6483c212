"""The transfer study's verdicts: every bound kind of every cell tested against its unsafe count.

    python -m experiments.transfer_verdicts [OUT]     # default results/transfer

Reads ``OUT/transfer.csv`` (stage 2 of experiments.transfer), adds the verdict columns
(testbed.stats.verdict: ``violated`` / ``vacuous`` / ``untestable`` / ``holds``, the trials a test
would need and their cost at the cell's measured core-seconds per trial, the tightness where a bound
holds) and writes the CSV back, with ``verdicts.md`` (the counts per variant and bound kind first,
then the cells that hold and those that cannot be tested) and ``verdicts.png``. A CSV written before
the verdicts existed is upgraded: its ``bound_estimated*`` columns are the plug-in bound (renamed
``bound_plugin*``) and its ``bound_holds*`` columns, true by construction wherever nothing failed or
the bound was ~1, are dropped. A cell whose trials are not on this machine keeps ``bound_certified``
empty: the certified bound needs the trials and the new audit
(``python -m experiments.transfer --aggregate-only`` on the trial files computes it).

The verdicts compare the unsafe count (falls competing: a fall ends a trial before it can be unsafe)
with each bound; ``verdict_*_falls_as_failures`` counts falls as failures too (an upper bound on the
rate, and a statement Thm. 3 does not make: h does not measure falls).
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from experiments.transfer_study import Study
from testbed.runner.cli import ArgumentParser, UsageError
from testbed.stats import LEVEL
from testbed.stats.floors import certified_floor
from testbed.stats.verdict import BOUND_KINDS as KINDS
from testbed.stats.verdict import judge_kinds

LEGACY = {"bound_estimated": "bound_plugin", "bound_estimated_point": "bound_plugin_point"}
DROPPED = (
    "bound_holds",
    "bound_holds_analytic",
    "bound_holds_falls_as_failures",
    "bound_minus_failure",
)


def verdict_columns(row: dict, level: float = LEVEL) -> dict:
    """Verdict columns of one CSV row (``bound_<kind>``, ``unsafe``, ``falls``, ``diverged``,
    ``trials``, ``core_seconds_per_trial``); a kind whose bound is missing gets ``not computed``."""
    n, unsafe = int(row["trials"]), int(row["unsafe"])
    worst = unsafe + int(row["falls"]) + int(row["diverged"])
    secs = row.get("core_seconds_per_trial", math.nan)
    secs = float(secs) if secs is not None and math.isfinite(float(secs)) else None
    bounds = {}
    for kind in KINDS:
        b = row.get(f"bound_{kind}", math.nan)
        bounds[kind] = math.nan if b in (None, "") else float(b)
    out = {}
    for kind, judged in judge_kinds(bounds, unsafe, worst, n, level, secs).items():
        if judged is None:
            out.update(
                {
                    f"verdict_{kind}": "not computed",
                    f"verdict_{kind}_falls_as_failures": "not computed",
                    f"trials_to_test_{kind}": math.nan,
                    f"core_hours_{kind}": math.nan,
                    f"tightness_{kind}": math.nan,
                    f"tightness_low_{kind}": math.nan,
                    f"tightness_high_{kind}": math.nan,
                }
            )
            continue
        v, falls = judged
        out.update(
            {
                f"verdict_{kind}": v.verdict,
                f"verdict_{kind}_falls_as_failures": falls.verdict,
                f"trials_to_test_{kind}": math.nan
                if v.trials_to_test is None
                else v.trials_to_test,
                f"core_hours_{kind}": math.nan if v.core_hours is None else v.core_hours,
                f"tightness_{kind}": v.tightness,
                f"tightness_low_{kind}": v.tightness_low,
                f"tightness_high_{kind}": v.tightness_high,
            }
        )
    out["verdict"] = out["verdict_certified"]
    return out


def upgrade(row: dict, audit_states: int, steps: int) -> dict:
    """A stored row with the current bound names, the design's certified floor and the verdict
    columns.

    ``certified_floor`` is the smallest bound `testbed.stats.certify.certify` can give with the
    cell's trials, ``audit_states`` audited states per trial and horizon ``steps``, whatever the
    data (`certified_floor`). Where it is 1 the certified bound is 1 without the trials
    (``certified_from`` "design floor"); otherwise a cell without its trials keeps it empty.
    """
    row = {LEGACY.get(k, k): v for k, v in row.items() if k not in DROPPED}
    row.setdefault("bound_certified", math.nan)
    floor = certified_floor(int(row["trials"]), audit_states, steps)
    row["certified_floor"] = floor
    if not math.isfinite(float(row["bound_certified"])) and floor >= 1.0:
        row["bound_certified"], row["certified_from"] = 1.0, "design floor"
    else:
        row.setdefault("certified_from", "trials")
        if not math.isfinite(float(row["bound_certified"])):
            row["certified_from"] = ""
    row.update(verdict_columns(row))
    return row


def read_rows(path) -> list[dict]:
    """CSV rows with numbers parsed (text columns kept)."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            parsed = {}
            for k, v in row.items():
                try:
                    parsed[k] = float(v) if v not in ("", "nan") else math.nan
                except ValueError:
                    parsed[k] = v
            rows.append(parsed)
    return rows


def write_rows(path: Path, rows: list[dict]) -> None:
    """Atomically: a temporary file in the same folder, fsync'd, renamed over ``path``."""
    fields = list(dict.fromkeys(k for r in rows for k in r))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _g(x, digits=2) -> str:
    if x is None or math.isnan(float(x)):
        return "-"
    return "inf" if math.isinf(float(x)) else f"{float(x):.{digits}g}"


def counts_table(rows: list[dict]) -> str:
    """Markdown: per variant and bound kind, how many cells got each verdict."""
    names = ("violated", "holds", "untestable", "vacuous", "not computed")
    lines = [
        "| variant | bound | cells | " + " | ".join(names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        for kind in KINDS:
            got = [r[f"verdict_{kind}"] for r in mine]
            lines.append(
                f"| {variant} | {kind} | {len(mine)} | "
                + " | ".join(str(got.count(x)) for x in names)
                + " |"
            )
    return "\n".join(lines)


def holds_table(rows: list[dict], kind: str) -> str:
    """Markdown: the cells whose ``kind`` bound holds, with its tightness (bound / rate) and
    interval."""
    lines = [
        "| variant | dmax | alpha | trials | unsafe | rate | bound | bound / rate [interval] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r[f"verdict_{kind}"] != "holds":
            continue
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['unsafe'])} | {_g(r['unsafe'] / r['trials'], 3)} | "
            f"{_g(r[f'bound_{kind}'], 3)} | {_g(r[f'tightness_{kind}'], 3)} "
            f"[{_g(r[f'tightness_low_{kind}'], 3)}, {_g(r[f'tightness_high_{kind}'], 3)}] |"
        )
    return "\n".join(lines) if len(lines) > 2 else "(none)"


def untestable_table(rows: list[dict], kind: str) -> str:
    """Markdown: the cells whose ``kind`` bound cannot be tested, and what a test would cost."""
    lines = [
        "| variant | dmax | alpha | trials | bound | trials to test | core-hours |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r[f"verdict_{kind}"] != "untestable":
            continue
        need = r[f"trials_to_test_{kind}"]
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{_g(r[f'bound_{kind}'], 3)} | {_g(need, 3) if math.isfinite(need) else '> 1e9'} | "
            f"{_g(r[f'core_hours_{kind}'], 3)} |"
        )
    return "\n".join(lines) if len(lines) > 2 else "(none)"


def floor_table(K: int) -> str:
    """Markdown: the design floor (`certified_floor`) for trials x audited states per trial."""
    trials, states = (500, 2000, 10_000), (1, 5, 10, K - 1)
    lines = [
        "| trials \\ audited states per trial | " + " | ".join(map(str, states)) + " |",
        "|---|" + "---|" * len(states),
    ]
    for n in trials:
        cells = " | ".join(_g(certified_floor(n, S, K), 2) for S in states)
        lines.append(f"| {n} | {cells} |")
    return "\n".join(lines)


def report(rows: list[dict], audit_states: int) -> str:
    """``verdicts.md``: tables first, generated from the rows."""
    have_cert = sum(r["verdict_certified"] != "not computed" for r in rows)
    parts = [
        "# Transfer study: verdicts",
        "",
        f"{len(rows)} cells. Verdict of each bound against the unsafe count (falls competing), "
        f"two-sided {LEVEL:.0%} Clopper-Pearson; `untestable`: power < 0.8 against twice the "
        "bound (docs/certified-bound.md, section 7).",
        "",
        "## Verdict counts",
        "",
        counts_table(rows),
        "",
        "## Cells where the analytic bound holds (tightness = bound / unsafe rate)",
        "",
        holds_table(rows, "analytic"),
        "",
        "## Cells where the plug-in bound (a heuristic) holds",
        "",
        holds_table(rows, "plugin"),
        "",
        "## Analytic bound: cells too rare to test with these trials",
        "",
        untestable_table(rows, "analytic"),
        "",
        "## The certified bound",
        "",
    ]
    by_floor = [r for r in rows if r.get("certified_from") == "design floor"]
    if have_cert - len(by_floor):
        parts += [holds_table(rows, "certified"), ""]
    parts.append(f"Computed in {have_cert} of {len(rows)} cells.")
    if by_floor:
        n = sorted({int(r["trials"]) for r in by_floor})
        parts.append(
            f"In {len(by_floor)} of them it is 1 by design, without the trials: with "
            f"{', '.join(map(str, n))} trials and {audit_states} audited state(s) per trial, the "
            "trial and state masses alone sum to 1 or more even with no trial exceeding and no "
            "state flagged (the design floor, `certified_floor`, docs/certified-bound.md, "
            "section 5). So the certified verdict is vacuous there whatever the trials hold. A "
            "design that can certify needs more trials or more audited states per trial; the "
            "floor (capped at 1) is"
        )
        parts += ["", floor_table(int(by_floor[0]["K"]))]
    if have_cert < len(rows):
        parts.append(
            "The others' trial files are not in the repository, and the certified bound needs "
            "them (the stopped h paths, the per-step model margins) and the new audit (several "
            "states per trial, fallen pushes kept): rerun their cells to get it."
        )
    return "\n".join(parts) + "\n"


def figure(rows: list[dict], path: Path) -> None:
    """One panel per bound kind and variant: the verdict of every (dmax, alpha) cell."""
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.colors import ListedColormap  # noqa: PLC0415

    names = ("violated", "holds", "untestable", "vacuous", "not computed")
    colors = ("tab:red", "tab:green", "0.75", "khaki", "white")
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    dmaxs = sorted({r["dmax"] for r in rows})
    alphas = sorted({r["alpha"] for r in rows})
    fig, axes = plt.subplots(
        len(KINDS),
        len(variants),
        figsize=(3.2 * len(variants), 2.8 * len(KINDS)),
        squeeze=False,
        constrained_layout=True,
    )
    for i, kind in enumerate(KINDS):
        for j, variant in enumerate(variants):
            ax = axes[i, j]
            grid = np.full((len(alphas), len(dmaxs)), len(names) - 1)
            for r in rows:
                if r["variant"] == variant:
                    grid[alphas.index(r["alpha"]), dmaxs.index(r["dmax"])] = names.index(
                        r[f"verdict_{kind}"]
                    )
            ax.imshow(
                grid, cmap=ListedColormap(colors), vmin=0, vmax=len(names) - 1, origin="lower"
            )
            for (a, d), v in np.ndenumerate(grid):
                ax.text(
                    d,
                    a,
                    names[v].replace("not computed", "n/c"),
                    ha="center",
                    va="center",
                    fontsize=6.5,
                )
            ax.set_xticks(range(len(dmaxs)), [f"{d:g}" for d in dmaxs])
            ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas])
            ax.set_title(f"{variant}: {kind} bound", fontsize=9)
            ax.set_xlabel("dmax [m/s]", fontsize=8)
            ax.set_ylabel("alpha", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _study_report(out: Path) -> None:
    """Regenerate the study's ``report.md`` from the upgraded CSV (its figures need the trials'
    curves and are left as they are)."""

    # import cycle: transfer_report and transfer_aggregate import this module
    from experiments.transfer_aggregate import read_csv  # noqa: PLC0415
    from experiments.transfer_report import report as study_report  # noqa: PLC0415

    if (out / "study.json").is_file():
        study = Study(**json.loads((out / "study.json").read_text()))
        study_report(out, read_csv(out / "transfer.csv"), study)


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.transfer_verdicts", description=__doc__.split("\n")[0]
    )
    p.add_argument(
        "out",
        nargs="?",
        default="results/transfer",
        help="the study's folder, with transfer.csv (default results/transfer)",
    )
    out = Path(p.parse_args(argv).out)
    path = out / "transfer.csv"
    if not path.is_file():
        raise UsageError(
            f"OUT: no transfer.csv in {out} (run python -m experiments.transfer first)"
        )
    if not os.access(out, os.W_OK):
        raise UsageError(f"OUT: {out} is not writable (the CSV and the report are rewritten there)")
    if not (out / "study.json").is_file():
        raise UsageError(f"OUT: no study.json in {out} (the design: trials, audit states, K)")
    study = Study(**json.loads((out / "study.json").read_text()))
    rows = [upgrade(r, study.audit_states, study.steps) for r in read_rows(path)]
    write_rows(path, rows)
    _study_report(out)
    text = report(rows, study.audit_states)
    fd, tmp = tempfile.mkstemp(dir=out, suffix=".md.tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, out / "verdicts.md")
    fd, tmp = tempfile.mkstemp(dir=out, suffix=".png")
    os.close(fd)
    figure(rows, Path(tmp))
    os.replace(tmp, out / "verdicts.png")
    print(text.split("## Cells")[0])
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
