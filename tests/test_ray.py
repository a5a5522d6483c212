"""Ray backend: the same records as the local backend on a real local Ray cluster, resume across
backends.

Skipped only when Ray is not importable (install the extra: ``pip install -e '.[test,ray]'``); the
test of the one-line error without Ray runs everywhere.
"""

import functools
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from testbed.runner.pool import run_trials
from testbed.runner.ray_backend import session
from testbed.runner.run_folder import read_trials

ROOT = Path(__file__).resolve().parents[1]
HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAS_RAY, reason="ray is not installed (pip install -e '.[test,ray]')"
)
_TIMING = ("wall_seconds", "trial_seconds")


def draws(index, seed_seq):
    """A cheap trial from the trial's own stream; trials 2, 6, 10, ... raise."""
    if index % 4 == 2:
        raise RuntimeError(f"trial {index} fell")
    x = np.random.default_rng(seed_seq).normal(size=3)
    return {"x": x, "min": x.min(), "n": np.int64(3)}


@pytest.fixture(scope="module")
def ray_cluster():
    """One real local Ray instance (2 CPUs) for the module; run_trials reuses it and leaves it
    running."""
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[test,ray]')")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/

    with session(workers=2) as cpus:
        yield cpus


def _strip(records):
    return [{k: v for k, v in r.items() if k not in _TIMING} for r in records]


@needs_ray
def test_ray_records_equal_local_records(ray_cluster, tmp_path):
    local = run_trials(draws, 11, 3, tmp_path / "local.jsonl", workers=2, progress=False, chunk=3)
    remote = run_trials(
        draws, 11, 3, tmp_path / "ray.jsonl", workers=2, progress=False, backend="ray", chunk=3
    )
    assert ray_cluster == 2
    assert remote == local
    assert remote[2] == {"trial": 2, "error": "RuntimeError: trial 2 fell"}
    on_disk = sorted(
        (json.loads(x) for x in (tmp_path / "ray.jsonl").read_text().splitlines()),
        key=lambda r: r["trial"],
    )
    assert on_disk == local  # each trial once, same lines


def mark_warm(folder):
    with open(Path(folder) / str(os.getpid()), "a") as f:
        f.write("warm\n")


def warm_draws(folder, index, seed_seq):
    """A trial that says whether its process had warmed up before it."""
    return {
        "x": np.random.default_rng(seed_seq).normal(size=2),
        "warm": (Path(folder) / str(os.getpid())).exists(),
    }


@needs_ray
def test_ray_workers_warm_up_once_each_and_records_equal_local(ray_cluster, tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()
    fn, warm = functools.partial(warm_draws, marks), functools.partial(mark_warm, marks)
    remote = run_trials(
        fn, 8, 1, tmp_path / "ray.jsonl", workers=2, progress=False, backend="ray", warmup=warm
    )
    local = run_trials(fn, 8, 1, tmp_path / "local.jsonl", workers=2, progress=False, warmup=warm)
    assert remote == local and all(r["warm"] for r in remote)
    assert all(p.read_text().count("warm") == 1 for p in marks.iterdir())  # once per worker process


@needs_ray
def test_resume_across_backends(ray_cluster, tmp_path):
    ref = run_trials(
        draws, 9, 7, tmp_path / "ref.jsonl", workers=1, progress=False, config={"a": 1}
    )
    out = tmp_path / "trials.jsonl"
    run_trials(draws, 4, 7, out, workers=1, progress=False, config={"a": 1})  # "preempted" after 4
    resumed = run_trials(
        draws, 9, 7, out, progress=False, resume=True, config={"a": 1}, backend="ray"
    )
    assert resumed == ref
    assert sorted(r["trial"] for r in map(json.loads, out.read_text().splitlines())) == list(
        range(9)
    )
    with pytest.raises(ValueError, match="config differs"):
        run_trials(draws, 9, 7, out, progress=False, resume=True, config={"a": 2}, backend="ray")


@needs_ray
@pytest.mark.slow
def test_cli_biped_trials_equal_on_ray_and_local(tmp_path):
    """Real short biped trials through the CLI: its own local Ray instance (started and shut
    down)."""
    args = [
        "--dmax",
        "0.1",
        "--trials",
        "2",
        "--steps",
        "4",
        "--seed",
        "1",
        "--audit-pushes",
        "5",
        "--quiet",
        "--no-video",
        "--workers",
        "2",
    ]
    runs = {}
    for backend in ("local", "ray"):
        out = tmp_path / backend
        res = subprocess.run(
            [sys.executable, "-m", "testbed.run", *args, "--backend", backend, "--out", str(out)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        runs[backend] = (
            read_trials(out / "trials.jsonl"),
            json.loads((out / "results.json").read_text()),
        )
    (loc, loc_res), (ray_, ray_res) = runs["local"], runs["ray"]
    assert sorted(loc) == sorted(ray_) == [0, 1]
    assert _strip([loc[i] for i in range(2)]) == _strip([ray_[i] for i in range(2)])
    assert all("error" not in r for r in loc.values())
    for key in (
        "failure_rate",
        "bias_hat",
        "delta_hat",
        "sigma_hat",
        "bound_plugin",
        "bound_analytic",
        "reduced_failure_rate",
        "falls",
        "unsafe",
    ):
        assert loc_res[key] == ray_res[key], key
    assert ray_res["backend"] == "ray" and loc_res["backend"] == "local"


@needs_ray
@pytest.mark.slow
def test_sigterm_during_a_ray_run_saves_trials_and_resume_completes(tmp_path):
    out = tmp_path / "run"
    args = [
        sys.executable,
        "-m",
        "testbed.run",
        "--dmax",
        "0.1",
        "--trials",
        "6",
        "--steps",
        "4",
        "--seed",
        "2",
        "--audit-states",
        "0",
        "--quiet",
        "--no-video",
        "--workers",
        "1",
        "--backend",
        "ray",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(
        args,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    trials = out / "trials.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and not (trials.exists() and read_trials(trials)):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)  # what a scheduler sends; Ray's own handler would sys.exit
    _, err = proc.communicate(timeout=120)
    saved = read_trials(trials)
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err and 1 <= len(saved) < 6
    res = subprocess.run(args + ["--resume"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert sorted(read_trials(trials)) == list(range(6))
    assert len(trials.read_text().splitlines()) == 6  # nothing lost, nothing twice


def test_without_ray_the_backend_is_a_one_line_error(tmp_path):
    code = (
        "import sys; sys.modules['ray'] = None\n"  # import ray raises ImportError
        "from testbed.run import main\nfrom testbed.runner.cli import cli_main\n"
        f"cli_main(main, ['--backend', 'ray', '--trials', '1', '--steps', '2', '--no-video', "
        f"'--out', {str(tmp_path / 'x')!r}])"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    err = res.stderr.strip()
    assert (
        res.returncode == 2
        and err.startswith("error: ")
        and "\n" not in err
        and "ray" in err.lower()
    )
    assert not (tmp_path / "x" / "trials.jsonl").exists()


def test_bad_backend_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown backend"):
        run_trials(draws, 2, 0, tmp_path / "a.jsonl", backend="dask", progress=False)
    with pytest.raises(ValueError, match="address is for backend='ray' only"):
        run_trials(draws, 2, 0, tmp_path / "a.jsonl", address="auto", progress=False)
    assert not (tmp_path / "a.jsonl").exists()
