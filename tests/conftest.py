"""Test configuration: headless rendering backend chosen before MuJoCo is imported anywhere."""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from short_run import RUN, run_cli, strip_timing  # noqa: E402

from testbed.runner.run_folder import read_trials  # noqa: E402


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """An uninterrupted short run (tests/short_run.py): what every fault's resume must reproduce."""
    out = tmp_path_factory.mktemp("ref") / "run"
    res = run_cli([*RUN, "--no-video", "--out", str(out)])
    assert res.returncode == 0, res.stderr[-2000:]
    return out, strip_timing(read_trials(out / "trials.jsonl"))
