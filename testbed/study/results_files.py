"""The files a validation run (or a cell of the transfer study) aggregates to: ``results.json``
(testbed.study.compare.aggregate's results) and ``curves.npz`` (its per-k curves), each written
atomically (testbed.runner.atomic)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from testbed.runner.atomic import replacing, write_text_atomic
from testbed.runner.run_folder import json_default


def write_results(folder: Path, res: dict) -> None:
    """``folder/results.json``: ``res`` as indented JSON (numpy values converted)."""
    write_text_atomic(
        folder / "results.json", json.dumps(res, indent=2, default=json_default) + "\n"
    )


def write_curves(folder: Path, curves: dict) -> None:
    """``folder/curves.npz``: each curve as an array, compressed."""
    with replacing(folder / "curves.npz") as tmp:
        np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in curves.items()})
