"""docs/results.md and the README's results block are generated from results/, and CI checks
them."""

import shutil
import subprocess
import sys
from pathlib import Path

from experiments.docs_results import BEGIN, END, readme_block, results_md

ROOT = Path(__file__).resolve().parents[1]


def test_generated_from_the_stored_results(tmp_path):
    shutil.copytree(
        ROOT / "results" / "transfer",
        tmp_path / "results" / "transfer",
        ignore=shutil.ignore_patterns("*.png"),
    )
    text = results_md(tmp_path)
    assert (
        "## Transfer study: 64 cells, 32000 trials" in text
        and "| nominal | analytic | 16 |" in text
    )
    assert (
        "Coverage" not in text
    )  # no coverage results in this root: no section, no invented numbers
    block = readme_block(tmp_path)
    assert (
        block.count("\n") == 6
        and "nominal: 16 cells x 500 trials" in block
        and "tightness" in block
    )


def test_check_passes_on_the_repository_and_readme_has_the_block():
    readme = (ROOT / "README.md").read_text()
    assert readme.index(BEGIN) < readme.index(END)
    res = subprocess.run(
        [sys.executable, "-m", "experiments.docs_results", "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
