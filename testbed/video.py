"""Render one recorded trial of a run, re-simulated deterministically from its seed.

    python -m testbed.video RUN_DIR --trial N [--out FILE.mp4] [--width 640 --height 360 --fps 20]

The trial is re-run from the run's seed and configuration (``RUN_DIR/trials.run.json``): trial N
gets the runner's child N of ``SeedSequence(seed)``, so the walk, its pushes and its footsteps are
exactly those recorded in ``trials.jsonl`` (the re-simulated ``h(x_k)`` is compared with the record
and a mismatch is reported). Frames come from the scene's ``track`` camera, offscreen through EGL,
or OSMesa with a notice (testbed.sim.render); the footstep markers show the last placed footsteps
and the current target.

Every argument is checked before anything is rendered (the run folder and its metadata, the trial,
the frame size against the scene's offscreen buffer, the fps, that ``--out`` can be written); a bad
one is one line on stderr and exit code 2. A trial that the run has not recorded (yet) is rendered
with a notice: its video cannot be checked against a record. The MP4 is written atomically (no
truncated file on a failure).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from testbed.runner.cli import ArgumentParser, UsageError, check_choice, check_out_file, cli_main
from testbed.runner.run_folder import metadata_path, read_metadata, read_trials
from testbed.sim import gl_backend, render  # gl_backend sets the MUJOCO_GL defaults on import
from testbed.study.scenario import scene_model
from testbed.study.trial import TrialConfig, run_trial

WIDTH, HEIGHT, FPS = 640, 360, 20  # px, px, frames per simulated second
MAX_SIZE = (1280, 720)  # testbed.sim.scene.OFFSCREEN_SIZE (not imported here: it imports mujoco)
MAX_FPS = (
    120.0  # frames per simulated second (each frame is kept in memory until the MP4 is written)
)
CAMERAS = ("track", "overview")


def load_run(run_dir) -> tuple[dict, int, int]:
    """(trial config dict, seed, n_trials) of a run folder."""
    meta_path = metadata_path(Path(run_dir) / "trials.jsonl")
    if not meta_path.exists():
        raise UsageError(f"'{run_dir}' is not a run folder (no {meta_path.name})")
    try:
        meta = read_metadata(meta_path)
    except ValueError as err:
        raise UsageError(str(err)) from None
    trial = meta["config"].get("trial")
    if not isinstance(trial, dict):
        raise UsageError(
            f"{meta_path} has no trial configuration (not written by python -m testbed.run?)"
        )
    return trial, int(meta["seed"]), int(meta["n_trials"])


def render_trial(
    run_dir,
    trial: int,
    out=None,
    width: int = WIDTH,
    height: int = HEIGHT,
    fps: float = FPS,
    camera: str = "track",
) -> dict:
    """Re-simulate trial ``trial`` of a run and write its MP4.

    Returns:
      ``{"path", "frames", "outcome", "matches_record"}`` (None when the trial is not on disk).

    Raises:
      gl_backend.RenderError: no offscreen GL backend.
    """
    config_dict, seed, _ = load_run(run_dir)
    config = TrialConfig(**config_dict)
    out = Path(out) if out is not None else Path(run_dir) / f"trial_{trial:04d}.mp4"
    gl_backend.require_gl()
    model = scene_model(config.model)
    recorder = render.VideoRecorder(
        model, width=width, height=height, fps=fps, camera=camera, shadows=False
    )

    def on_tick(data, controller):
        if recorder.capture(data):
            # Markers are visual-only mocap bodies (no contact, no mass): they do not change the
            # dynamics.
            feet = [e.landed_xy for e in controller.events[-(7):]]
            target = getattr(controller, "target", None)
            if controller.phase == "single" and target is not None:
                feet.append(target[:2])
            render.set_footstep_markers(model, data, np.array(feet).reshape(-1, 2))

    seed_seq = np.random.SeedSequence(seed).spawn(trial + 1)[trial]
    try:
        record = run_trial(config, trial, seed_seq, on_tick=on_tick, audit=False, model=model)
        recorder.save(out)
        frames = len(recorder.frames)
    finally:
        recorder.close()
    stored = read_trials(Path(run_dir) / "trials.jsonl").get(trial)
    matches = None
    if stored is not None and "h" in stored:
        a, b = np.asarray(stored["h"], dtype=float), np.asarray(record["h"], dtype=float)
        matches = bool(a.shape == b.shape and np.allclose(a, b, rtol=0, atol=1e-9))
    return {
        "path": str(out),
        "frames": frames,
        "outcome": record["outcome"],
        "matches_record": matches,
    }


def parse_args(argv):
    p = ArgumentParser(prog="python -m testbed.video", description=__doc__.split("\n")[0])
    p.add_argument("run_dir", help="a run folder written by python -m testbed.run")
    p.add_argument("--trial", type=int, default=0, help="trial index (0-based)")
    p.add_argument("--out", default=None, help="output MP4 (default RUN_DIR/trial_NNNN.mp4)")
    p.add_argument(
        "--width", type=int, default=WIDTH, help=f"frame width, px (even, at most {MAX_SIZE[0]})"
    )
    p.add_argument(
        "--height", type=int, default=HEIGHT, help=f"frame height, px (even, at most {MAX_SIZE[1]})"
    )
    p.add_argument(
        "--fps", type=float, default=FPS, help=f"frames per simulated second (0 to {MAX_FPS:g})"
    )
    p.add_argument(
        "--camera", default="track", help="scene camera: track (follows the COM) or overview"
    )
    return p.parse_args(argv)


def check_args(args) -> Path:
    """Everything checked before rendering; returns the output path."""
    _, _, n_trials = load_run(args.run_dir)
    if not 0 <= args.trial < n_trials:
        raise UsageError(f"trial must be in [0, {n_trials}), got {args.trial}")
    for name, most in zip(("width", "height"), MAX_SIZE):
        v = getattr(args, name)
        if v <= 0 or v % 2 or v > most:
            raise UsageError(f"--{name} must be an even number of pixels from 2 to {most}, got {v}")
    if not 0 < args.fps <= MAX_FPS:
        raise UsageError(f"--fps must be in (0, {MAX_FPS:g}], got {args.fps}")
    check_choice("camera", args.camera, CAMERAS)
    out = (
        Path(args.out)
        if args.out is not None
        else Path(args.run_dir) / f"trial_{args.trial:04d}.mp4"
    )
    check_out_file(out, "--out")
    try:
        recorded = args.trial in read_trials(Path(args.run_dir) / "trials.jsonl")
    except ValueError as err:
        raise UsageError(str(err)) from None
    if not recorded:
        print(
            f"notice: trial {args.trial} is not recorded in {Path(args.run_dir) / 'trials.jsonl'} "
            "(yet); rendering it anyway, without checking it against a record",
            file=sys.stderr,
        )
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    gl_backend.configure_gl(probe=True)
    args.out = check_args(args)
    try:
        info = render_trial(
            args.run_dir, args.trial, args.out, args.width, args.height, args.fps, args.camera
        )
    except gl_backend.RenderError as err:
        raise UsageError(str(err)) from None
    print(f"trial {args.trial}: {info['outcome']}, {info['frames']} frames -> {info['path']}")
    if info["matches_record"] is False:
        print(
            "warning: the re-simulation differs from the recorded trial (different code or model?)",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    cli_main(main)
