"""Every CLI, every bad input: one line on stderr naming the option and the allowed values, exit 2,
nothing written.

Table-driven over all command-line tools (testbed.run, testbed.video and every CLI in experiments/).
The cases run in-process through ``cli_main`` (each fails in its argument checks, before any
simulation); a few run as ``python -m`` to check the real entry point. See tests/test_faults.py for
faults during a run.
"""

import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import experiments
from experiments.walk import MAX_VIDEO_SIZE
from testbed.runner.cli import cli_main
from testbed.sim.scene import OFFSCREEN_SIZE
from testbed.study.trial import TrialConfig
from testbed.video import MAX_SIZE, main

ROOT = Path(__file__).resolve().parents[1]

# (module, argv, words the one line must contain). OUT, FILE, RUN are replaced per test: a fresh
# folder that must stay uncreated, an existing regular file that must stay unchanged, and a folder
# that is not a run.
CASES = [
    ("testbed.run", ["--trials", "1000000000000"], ["trials", "<= 1000000"]),
    ("testbed.run", ["--trials", "0"], ["trials", ">= 1"]),
    ("testbed.run", ["--dmax", "1e300"], ["dmax", "(0, 10] m/s"]),
    ("testbed.run", ["--dmax", "inf"], ["dmax", "finite"]),
    ("testbed.run", ["--alpha", "1e300"], ["alpha", "(0, 1]"]),
    ("testbed.run", ["--workers", "1000"], ["workers", "<= "]),
    ("testbed.run", ["--steps", "100000"], ["steps", "<= 10000"]),
    ("testbed.run", ["--seed", "-1"], ["seed", ">= 0"]),
    ("testbed.run", ["--seed", str(2**64)], ["seed", "<= 18446744073709551615"]),
    ("testbed.run", ["--audit-pushes", "100000000"], ["audit-pushes", "<= 10000"]),
    ("testbed.run", ["--audit-states", "-1"], ["audit-states", ">= 0"]),
    ("testbed.run", ["--trials", "x"], ["trials", "integer"]),
    ("testbed.run", ["--bogus"], ["unrecognized arguments: --bogus", "--help"]),
    ("testbed.run", ["--backend", "dask"], ["backend", "local, ray"]),
    ("testbed.run", ["--address", "auto"], ["--address", "--backend ray"]),
    ("testbed.run", ["--resume", "--overwrite", "--out", "OUT"], ["--resume", "--overwrite"]),
    ("testbed.run", ["--out", "FILE"], ["output folder", "not a folder", "--out"]),
    ("testbed.run", ["--out", "FILE/sub"], ["output folder", "--out"]),
    ("testbed.run", ["--resume", "--out", "OUT"], ["--resume", "no run folder", "--out"]),
    ("testbed.run", ["--resume", "--out", "RUN"], ["--resume", "holds no run", "--out"]),
    ("testbed.run", ["--trials", "auto", "--max-trials", "0"], ["max-trials", ">= 1"]),
    ("testbed.run", ["--trials", "5", "--max-trials", "9"], ["--max-trials", "--trials auto"]),
    ("testbed.run", ["--trials", "auto", "--decide", "best"], ["decide", "certified"]),
    ("experiments.transfer_verdicts", ["OUT"], ["OUT", "no transfer.csv"]),
    ("experiments.certified_cells", ["RUN"], ["RUN_DIR", "not a finished run folder"]),
    ("experiments.certified_cells", ["RUN", "--first", "1"], ["--first", ">= 2"]),
    ("experiments.coverage", ["--reps", "1", "--out", "OUT"], ["reps", ">= 2"]),
    (
        "experiments.coverage",
        ["--audit-states", "100", "--out", "OUT"],
        ["audit-states", "<= K - 1"],
    ),
    ("experiments.coverage", ["--only", "nope", "--out", "OUT"], ["--only", "choices"]),
    ("experiments.coverage", ["--bogus"], ["unrecognized arguments: --bogus"]),
    ("experiments.docs_results", ["--bogus"], ["unrecognized arguments: --bogus"]),
    ("experiments.timing_filtration", ["--study", "RUN"], ["--study", "no cell folder"]),
    ("experiments.timing_filtration", ["--study", "FILE"], ["--study", "not a folder"]),
    ("experiments.timing_filtration", [], ["the following arguments are required: --study"]),
    ("experiments.swing_replan", ["--study", "RUN"], ["--study", "no cell folder", "aware_replan"]),
    ("experiments.swing_replan", ["--study", "FILE"], ["--study", "not a folder"]),
    ("experiments.swing_replan", [], ["the following arguments are required: --study"]),
    ("experiments.swing_landing", ["--study", "RUN"], ["--study", "aware_landing"]),
    ("experiments.swing_landing", ["--study", "FILE"], ["--study", "not a folder"]),
    ("experiments.touchdown_timing", ["--cells", "RUN"], ["--cells", "no aware_landing/"]),
    ("experiments.touchdown_timing", ["--cells", "RUN", "--trials", "0"], ["trials", ">= 1"]),
    ("experiments.touchdown_timing", ["--cells", "RUN", "--first", "-1"], ["first", ">= 0"]),
    ("experiments.touchdown_timing", ["--cells", "RUN", "--decays", "a,b"], ["--decays", "rates"]),
    ("experiments.touchdown_timing", ["--cells", "RUN", "--decays", "-1"], ["--decays", "rates"]),
    ("experiments.touchdown_study", ["--study", "RUN"], ["--study", "aware_ontime"]),
    ("experiments.angular_momentum", ["--cells", "RUN"], ["--cells", "no aware_landing/"]),
    ("experiments.angular_momentum", ["--cells", "RUN", "--trials", "0"], ["trials", ">= 1"]),
    ("experiments.centroidal_terms", ["--cells", "RUN"], ["--cells", "no aware_ontime/"]),
    ("experiments.centroidal_terms", ["--cells", "RUN", "--trials", "0"], ["trials", ">= 1"]),
    ("experiments.centroidal_terms", ["--cells", "RUN", "--workers", "0"], ["workers", ">= 1"]),
    ("experiments.touchdown_study", ["--study", "FILE"], ["--study", "not a folder"]),
    ("experiments.state_study", ["--study", "RUN"], ["--study", "aware_alip/"]),
    ("experiments.state_study", ["--study", "FILE"], ["--study", "not a folder"]),
    ("experiments.state_error", ["--study", "RUN"], ["--study", "aware_centroidal/"]),
    ("experiments.state_error", ["--study", "FILE"], ["--study", "not a folder"]),
    ("experiments.state_features", ["RUN"], ["RUN_DIR", "not a finished run folder"]),
    ("experiments.scoreboard", ["--root", "RUN", "--out", "OUT"], ["--root", "study.csv"]),
    (
        "experiments.swing_landing",
        ["--study", "RUN", "--pilot", "FILE"],
        ["--pilot", "not a folder"],
    ),
    (
        "testbed.run",
        ["--timing-aware", "--timing-filtration", "later"],
        ["timing-filtration", "commit, final, touchdown"],
    ),
    (
        "testbed.run",
        ["--timing-filtration", "final"],
        ["--timing-filtration final", "--timing-aware"],
    ),
    ("testbed.run", ["--swing-reach", "10"], ["--swing-reach", "--swing-replan"]),
    (
        "testbed.run",
        ["--timing-aware", "--swing-replan", "--swing-reach", "-1"],
        ["swing-reach", "[0, 1000]"],
    ),
    ("testbed.run", ["--timing-lag", "filter"], ["--timing-lag filter", "--timing-aware"]),
    (
        "testbed.run",
        ["--timing-aware", "--swing-replan", "--timing-lag", "predict"],
        ["--timing-lag predict", "not with --swing-replan"],
    ),
    ("testbed.run", ["--timing-aware", "--timing-lag", "yes"], ["timing-lag", "off, predict"]),
    ("testbed.run", ["--timing-state", "alip"], ["--timing-state alip", "--timing-aware"]),
    ("testbed.run", ["--timing-aware", "--timing-state", "lip"], ["timing-state", "com, alip"]),
    ("experiments.certified_cells", [], ["the following arguments are required: runs"]),
    ("experiments.transfer_verdicts", ["RUN", "extra"], ["unrecognized arguments: extra"]),
    ("testbed.video", ["RUN"], ["not a run folder"]),
    ("testbed.video", ["OUT"], ["not a run folder"]),
    ("testbed.video", ["RUN", "--trial", "x"], ["--trial", "invalid int"]),
    ("experiments.walk", ["--seed", "-1"], ["seed", ">= 0"]),
    ("experiments.walk", ["--seed", "x"], ["seed", "integer"]),
    ("experiments.walk", ["--vx", "nan"], ["vx", "finite"]),
    ("experiments.walk", ["--vy", "5"], ["vy", "[-2, 2]"]),
    ("experiments.walk", ["--seconds", "1e9"], ["--seconds", "(0, 3600]"]),
    ("experiments.walk", ["--dmax", "-1"], ["dmax", ">= 0"]),
    ("experiments.walk", ["--model", "giant"], ["model", "light, nominal, heavy"]),
    ("experiments.walk", ["--video", "OUT/w.avi"], ["--video", ".mp4"]),
    ("experiments.walk", ["--video", "FILE/w.mp4"], ["--video", "output folder"]),
    (
        "experiments.walk",
        ["--video", "OUT/w.mp4", "--video-size", "4000", "4000"],
        ["--video-size", "1280"],
    ),
    (
        "experiments.walk",
        ["--video", "OUT/w.mp4", "--camera", "top"],
        ["camera", "track, overview"],
    ),
    ("experiments.transfer", ["--quick", "--out", "FILE"], ["output folder", "--out"]),
    ("experiments.transfer", ["--quick", "--out", "FILE/sub"], ["output folder", "--out"]),
    ("experiments.transfer", ["--trials", "10000000", "--out", "OUT"], ["trials", "<= 1000000"]),
    ("experiments.transfer", ["--seed", "-1", "--out", "OUT"], ["seed", ">= 0"]),
    ("experiments.transfer", ["--workers", "1000", "--out", "OUT"], ["workers", "<= "]),
    ("experiments.transfer", ["--dmax", "1e300", "--out", "OUT"], ["dmax", "<= 10"]),
    ("experiments.transfer", ["--variants", "giant", "--out", "OUT"], ["variant", "nominal"]),
    ("experiments.robust_timing", ["--out", "FILE"], ["output folder", "--out"]),
    (
        "experiments.robust_timing",
        ["--trials", "10000000", "--out", "OUT"],
        ["trials", "<= 1000000"],
    ),
    ("experiments.robust_timing", ["--workers", "1000", "--out", "OUT"], ["workers", "<= "]),
    ("experiments.timing_aware_study", ["--study", "RUN", "--out", "OUT"], ["--study", "no cell"]),
    ("experiments.timing_noise_budget", ["--study", "RUN", "--out", "OUT"], ["--study", "no cell"]),
    ("experiments.timing_fall_steps", ["--cell", "RUN", "--out", "OUT"], ["--cell", "no fixed"]),
    ("experiments.push_study", ["--out", "FILE"], ["output folder", "--out"]),
    (
        "experiments.push_study",
        ["--out", "OUT", "--trials", "1000000000"],
        ["trials", "<= 1000000"],
    ),
    ("experiments.push_study", ["--out", "OUT", "--vx", "nan"], ["vx", "finite"]),
    ("experiments.push_study", ["--out", "OUT", "--seed", "-1"], ["seed", ">= 0"]),
    ("experiments.push_study", ["--out", "OUT", "--seconds", "1e9"], ["--seconds", "3600"]),
    (
        "experiments.push_study",
        ["--out", "OUT", "--resume", "--overwrite"],
        ["--resume", "--overwrite"],
    ),
    ("experiments.push_study", ["--out", "OUT", "--resume"], ["--resume", "no run folder"]),
    ("testbed.study.plots", ["RUN"], ["RUN_DIR", "not a finished run folder"]),
    ("testbed.study.plots", [], ["the following arguments are required: run_dir"]),
    ("experiments.acceptance", ["--out", "FILE"], ["output folder", "--out"]),
    ("experiments.acceptance", ["--out", "OUT", "--seconds", "1e9"], ["--seconds", "3600"]),
    ("experiments.acceptance", ["--out", "OUT", "--workers", "1000"], ["workers", "<= "]),
    ("experiments.acceptance", ["--out", "OUT", "--gaits", "moonwalk"], ["gait", "forward"]),
    ("experiments.fig1_hlip", ["--out", "FILE"], ["output folder", "--out"]),
    ("experiments.fig1_hlip", ["--out", "OUT", "--trials", "1000000000"], ["trials", "<= 1000000"]),
    ("experiments.fig1_hlip", ["--out", "OUT", "--seed", "-1"], ["seed", ">= 0"]),
    ("experiments.fig1_hlip", ["--out", "OUT", "--dist", "cauchy"], ["--dist", "invalid choice"]),
    ("experiments.fig2_compare", ["--out", "FILE"], ["output folder", "--out"]),
    ("experiments.fig2_compare", ["--out", "OUT", "--K", "1000000"], ["--K", "<= 10000"]),
    ("experiments.fig3_issf", ["--out", "FILE"], ["output folder", "--out"]),
    (
        "experiments.fig3_issf",
        ["--out", "OUT", "--samples", "100000000"],
        ["--samples", "<= 1000000"],
    ),
    ("experiments.fig3_issf", ["--out", "OUT", "--seed", "-5"], ["seed", ">= 0"]),
    ("experiments.figures", ["--out", "FILE"], ["output folder", "--out"]),
    ("experiments.figures", ["--out", "OUT", "--trials", "1000000000"], ["trials", "<= 1000000"]),
    ("experiments.benchmark_reduced", ["--trials", "100000000"], ["--trials", "<= 1000000"]),
    ("experiments.benchmark_reduced", ["--repeats", "0"], ["--repeats", ">= 1"]),
    ("experiments.benchmark_walk", ["--seconds", "1e9"], ["--seconds", "3600"]),
    ("experiments.benchmark_walk", ["--dmax", "-1"], ["dmax", ">= 0"]),
    ("experiments.benchmark_swing", ["--bogus"], ["unrecognized arguments: --bogus"]),
    ("experiments.benchmark_scaling", ["--trials", "0"], ["trials", ">= 1"]),
    ("experiments.benchmark_scaling", ["--alpha", "2"], ["alpha", "(0, 1]"]),
    ("experiments.benchmark_scaling", ["--backend", "dask"], ["--backend", "invalid choice"]),
]
CLIS = sorted({m for m, _, _ in CASES})


def _places(tmp_path):
    file = tmp_path / "FILE"
    file.write_text("keep me\n")
    run = tmp_path / "RUN"
    run.mkdir()
    return {"OUT": tmp_path / "OUT", "FILE": file, "RUN": run}


def _fill(argv, places):
    out = []
    for a in argv:
        for key, path in places.items():
            if a == key or a.startswith(key + "/"):
                a = str(path) + a[len(key) :]
        out.append(a)
    return out


def _untouched(places):
    assert not places["OUT"].exists(), "a bad input created the output folder"
    assert places["FILE"].read_text() == "keep me\n"
    assert list(places["RUN"].iterdir()) == []


@pytest.mark.parametrize(
    "module, argv, words", CASES, ids=[f"{m.split('.')[-1]}:{' '.join(a)}" for m, a, _ in CASES]
)
def test_bad_input_is_one_line_and_exit_2(module, argv, words, tmp_path, capsys):
    places = _places(tmp_path)
    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as exc:
        cli_main(main, _fill(argv, places))
    out = capsys.readouterr()
    lines = out.err.splitlines()
    assert exc.value.code == 2, out.err
    assert len(lines) == 1 and lines[0].startswith("error: "), out.err
    for word in words:
        assert word in lines[0], (word, lines[0])
    _untouched(places)


def test_every_cli_is_in_the_table():

    clis = {
        f"experiments.{m.name}"
        for m in pkgutil.iter_modules(experiments.__path__)
        if "cli_main" in (ROOT / "experiments" / f"{m.name}.py").read_text()
    }
    assert clis | {"testbed.run", "testbed.video", "testbed.study.plots"} == set(CLIS)


@pytest.mark.parametrize(
    "module, argv, words",
    [
        ("testbed.run", ["--dmax", "1e300", "--out", "OUT"], ["dmax", "<= 10"]),
        ("testbed.video", ["RUN", "--width", "4000", "--height", "4000"], ["not a run folder"]),
        ("experiments.walk", ["--seed", "-1"], ["seed", ">= 0"]),
        ("experiments.transfer", ["--quick", "--out", "FILE"], ["output folder", "--out"]),
    ],
)
def test_the_real_entry_points(module, argv, words, tmp_path):
    places = _places(tmp_path)
    res = subprocess.run(
        [sys.executable, "-m", module, *_fill(argv, places)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = res.stderr.splitlines()
    assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert all(w in lines[0] for w in words), lines[0]
    _untouched(places)


def test_video_checks_size_and_output_before_rendering(tmp_path, capsys):
    """A real run folder (metadata only is enough: every check comes before the first frame)."""

    run = tmp_path / "run"
    run.mkdir()
    (run / "trials.run.json").write_text(
        json.dumps(
            {
                "format": 1,
                "seed": 0,
                "n_trials": 2,
                "trial_fn": "x",
                "config": {"trial": TrialConfig(steps=2).to_dict()},
            }
        )
    )
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv, words in [
        (["--width", "4000", "--height", "4000"], ["--width", str(MAX_SIZE[0])]),
        (["--fps", "inf"], ["--fps", "120"]),
        (["--trial", "2"], ["trial", "[0, 2)"]),
        (["--out", str(blocker / "v.mp4")], ["output folder", "--out"]),
        (["--out", str(run)], ["--out", ".mp4"]),
        (["--camera", "top"], ["camera", "track, overview"]),
    ]:
        with pytest.raises(SystemExit) as exc:
            cli_main(main, [str(run), *argv])
        lines = capsys.readouterr().err.splitlines()
        assert exc.value.code == 2 and len(lines) == 1 and all(w in lines[0] for w in words), (
            argv,
            lines,
        )
    (run / "trials.run.json").write_text('{"seed": 0}')
    with pytest.raises(SystemExit) as exc:
        cli_main(main, [str(run)])
    lines = capsys.readouterr().err.splitlines()
    assert exc.value.code == 2 and len(lines) == 1 and "trials.run.json is incomplete" in lines[0]
    assert sorted(p.name for p in run.iterdir()) == ["trials.run.json"]


def test_the_scene_buffer_limits_match():
    assert tuple(MAX_SIZE) == tuple(MAX_VIDEO_SIZE) == tuple(OFFSCREEN_SIZE)


def test_walk_json_is_strict():
    """No bare NaN: a walk too short for a step reports its RMS residuals as null."""
    res = subprocess.run(
        [sys.executable, "-m", "experiments.walk", "--seconds", "0.1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    report = json.loads(
        res.stdout.strip().splitlines()[-1], parse_constant=lambda c: pytest.fail(f"bare {c}")
    )
    assert report["rms_residual_c"] is None and report["steps"] == 0
