"""All of the paper's figures: ``python -m experiments.figures --out DIR [--trials N]``.

Runs Figure 1 with the exact HLIP model into ``DIR``, Figure 1 with the paper code's legacy matrix
into ``DIR/legacy``, then Figures 2 and 3 (experiments.fig2_compare, experiments.fig3_issf, imported
lazily) into ``DIR``. Every stage runs even if an earlier one failed; the exit code is 1 if any did.
"""

from __future__ import annotations

import importlib
import sys
import traceback
from pathlib import Path

from experiments import fig1_hlip
from testbed.reduced.model import FIGURE1_TRIALS
from testbed.runner.cli import ArgumentParser, check_out_dir, check_seed, check_trials


def main(argv=None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.figures", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--trials",
        type=int,
        default=FIGURE1_TRIALS,
        help="Figure 1 Monte-Carlo trials per cell (>= 1)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="root of the numpy SeedSequence for Figure 1"
    )
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error(f"--trials must be >= 1, got {args.trials}")
    check_trials(args.trials)
    check_seed(args.seed)
    check_out_dir(args.out)
    fig1 = ["--trials", str(args.trials), "--seed", str(args.seed)]
    stages = [
        ("fig1 (exact)", lambda: fig1_hlip.main(["--out", str(args.out), *fig1])),
        (
            "fig1 (legacy matrix)",
            lambda: fig1_hlip.main(["--out", str(args.out / "legacy"), "--legacy-matrix", *fig1]),
        ),
        (
            "fig2",
            lambda: importlib.import_module("experiments.fig2_compare").main(
                ["--out", str(args.out)]
            ),
        ),
        (
            "fig3",
            lambda: importlib.import_module("experiments.fig3_issf").main(["--out", str(args.out)]),
        ),
    ]
    failed = []
    for name, stage in stages:
        print(f"== {name}", flush=True)
        try:
            rc = stage()
        except Exception:  # report and go on with the other figures
            traceback.print_exc()
            rc = 1
        if rc:
            failed.append(name)
    if failed:
        print(f"figures: failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
