"""Walk the full-body biped and report how it went, as one JSON line at the end.

    python -m experiments.walk --vx 0.3 --vy 0 --seconds 60 [--dmax 0.2] [--seed 0]
                               [--video walk.mp4]

Reports ``fell``, ``seconds_walked``, ``mean_velocity`` (COM, last third), the RMS of the measured
pre-impact ``[c, v]`` against the exact HLIP prediction per axis (``rms_residual_c``/``_v`` are the
worst axis; ``..._xy`` give both), and the real-time factor.

``--video FILE`` renders the walk offscreen (EGL, OSMesa as the fallback) on the scene model
(``testbed.sim.scene``: obstacle, checker floor, tracking camera) to an MP4 at 30 frames/s, with the
planned footstep (the controller's current swing target) and the last landed footsteps drawn as
green markers (visual only; the physics is that of the robot-only model). If rendering fails, a
one-line warning is printed, the walk is still simulated and its JSON printed, and the exit status
is 2. That ``--video`` can be written (an .mp4 in a writable folder) is checked before the walk
starts.

The JSON line is strict JSON: a value that is not a number (an RMS over no steps) is ``null``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys

import numpy as np

from testbed.runner.cli import (
    ArgumentParser,
    UsageError,
    check_choice,
    check_dmax,
    check_number,
    check_out_file,
    check_seed,
    cli_main,
)
from testbed.sim import gl_backend
from testbed.sim.render import VideoRecorder, set_footstep_markers

VIDEO_SIZE = (960, 540)  # px
MAX_VIDEO_SIZE = (
    1280,
    720,
)  # testbed.sim.scene.OFFSCREEN_SIZE (not imported here: it imports mujoco)
MAX_SPEED = 2.0  # m/s, |--vx| and |--vy| (the walker falls well below it)
MAX_SECONDS = 3600.0  # simulated seconds
VIDEO_FPS = 30
EXIT_VIDEO = 2  # the walk ran and its numbers are printed, but the video could not be made


def parse_args(argv):
    p = ArgumentParser(prog="python -m experiments.walk", description=__doc__.split("\n")[0])
    p.add_argument(
        "--vx",
        type=float,
        default=0.0,
        help=f"desired forward velocity, m/s (|vx| <= {MAX_SPEED:g})",
    )
    p.add_argument(
        "--vy",
        type=float,
        default=0.0,
        help=f"desired lateral velocity, m/s (|vy| <= {MAX_SPEED:g})",
    )
    p.add_argument(
        "--seconds", type=float, default=20.0, help=f"simulated time, s (at most {MAX_SECONDS:g})"
    )
    p.add_argument(
        "--dmax",
        type=float,
        default=0.0,
        help="push size: radius of the COM velocity change per step, m/s (0: no pushes)",
    )
    p.add_argument("--seed", default=0, help="seed of the push sequence (an integer >= 0)")
    p.add_argument(
        "--ankle",
        action="store_true",
        help="release the centre of pressure (ankle strategy) instead of holding it",
    )
    p.add_argument("--model", default="nominal", help="leg-mass variant: light, nominal, heavy")
    p.add_argument("--video", default=None, help="write an MP4 of the walk to this file")
    p.add_argument(
        "--video-size",
        type=int,
        nargs=2,
        default=list(VIDEO_SIZE),
        metavar=("W", "H"),
        help="video frame size, px (even, at most 1280x720)",
    )
    p.add_argument(
        "--camera", default="track", help="scene camera: track (follows the robot) or overview"
    )
    return p.parse_args(argv)


def check_args(args) -> None:
    """Every argument, before the walk (and before a video file is opened)."""
    for name in ("vx", "vy"):
        check_number(name, getattr(args, name), -MAX_SPEED, MAX_SPEED)
    check_dmax(args.dmax, allow_zero=True)
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= MAX_SECONDS):
        raise UsageError(f"--seconds must be in (0, {MAX_SECONDS:g}], got {args.seconds}")
    args.seed = check_seed(args.seed)
    check_choice("model", args.model, ("light", "nominal", "heavy"))  # models.MODEL_VARIANTS
    if args.video:
        w, h = args.video_size
        if not (
            0 < w <= MAX_VIDEO_SIZE[0] and 0 < h <= MAX_VIDEO_SIZE[1] and w % 2 == 0 and h % 2 == 0
        ):
            raise UsageError(
                f"--video-size must be even W H with W <= {MAX_VIDEO_SIZE[0]}, H <= "
                f"{MAX_VIDEO_SIZE[1]}, got {w} {h}"
            )
        check_choice("camera", args.camera, ("track", "overview"))
        check_out_file(args.video, "--video")


def main(argv=None) -> int:
    args = parse_args(argv)
    check_args(args)

    gl_backend.configure_gl(
        probe=bool(args.video)
    )  # before anything imports mujoco; a bad MUJOCO_GL costs the video only
    # after main's configure_gl has set MUJOCO_GL
    from controllers.walking import WalkConfig  # noqa: PLC0415
    from models import load_variant  # noqa: PLC0415
    from testbed.sim.walk import WalkSpec, mean_velocity, run_walk, step_residuals  # noqa: PLC0415

    scale = _variant_scale(args.model)
    walk = dataclasses.replace(WalkConfig(), hold_cop=not args.ankle)
    spec = WalkSpec(v_des=(args.vx, args.vy), seconds=args.seconds, dmax=args.dmax, walk=walk)
    rng = np.random.default_rng(np.random.SeedSequence(args.seed))
    video, video_error = None, None
    if args.video:
        try:
            video = _Video(args, scale)
        except Exception as err:  # noqa: BLE001 - RenderError, or a GL library failing its own way
            video_error = err
    model = video.model if video is not None else load_variant(args.model)
    result = run_walk(model, spec, rng, on_tick=video.on_tick if video is not None else None)
    if video is not None:
        try:
            video.save(args.video)
        except Exception as err:  # noqa: BLE001 - ffmpeg, disk, GL: the numbers still count
            video_error = err
        finally:
            video.close()
    if video_error is not None:
        print(
            f"warning: no video ({type(video_error).__name__}: "
            f"{' '.join(str(video_error).split())[:300]})",
            file=sys.stderr,
        )
    res = step_residuals(result, walk.gait.hlip)
    rms = np.sqrt(np.mean(res**2, axis=0)) if len(res) else np.full(4, np.nan)
    report = {
        "fell": result.outcome == "fall",
        "outcome": result.outcome,
        "seconds_walked": round(result.seconds_walked, 4),
        "steps": len(result.events),
        "mean_velocity": mean_velocity(result).round(4).tolist(),
        "rms_residual_c": float(rms[:2].max()),
        "rms_residual_v": float(rms[2:].max()),
        "rms_residual_c_xy": rms[:2].round(5).tolist(),
        "rms_residual_v_xy": rms[2:].round(5).tolist(),
        "qp_failures": result.qp_failures,
        "retimed_steps": sum(e.retimed for e in result.events),
        "real_time_factor": round(result.seconds_walked / max(result.wall_seconds, 1e-9), 2),
    }
    if args.video:
        report["video"] = None if video_error is not None else args.video
    print(json.dumps(_strict(report), allow_nan=False))
    return EXIT_VIDEO if video_error is not None else 0


class _Video:
    """Scene model, recorder and footstep markers for ``--video`` (physics identical to the robot
    model)."""

    N_LANDED = 5  # landed footsteps drawn besides the current stance foot and the planned one

    def __init__(self, args, leg_mass_scale: float):
        # after main's configure_gl has set MUJOCO_GL
        from testbed.sim.scene import build_scene  # noqa: PLC0415

        width, height = args.video_size
        self.model = build_scene(leg_mass_scale=leg_mass_scale)
        self.recorder = VideoRecorder(self.model, width, height, VIDEO_FPS, camera=args.camera)

    def on_tick(self, data, controller) -> None:
        steps = [e.landed_xy for e in controller.events[-self.N_LANDED :]]
        if not steps:  # before the first impact: where the feet stand
            steps = [controller.robot.foot_pose(data, s)[0][:2] for s in "lr"]
        if controller.phase == "single" and getattr(controller, "target", None) is not None:
            steps.append(controller.target[:2])  # the planned footstep of the swing in progress
        set_footstep_markers(self.model, data, np.array(steps))
        self.recorder.capture(data)

    def save(self, path) -> None:
        self.recorder.save(path)

    def close(self) -> None:
        self.recorder.close()


def _strict(x):
    """``x`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_strict(v) for v in x]
    return x


def _variant_scale(name: str) -> float:
    # after main's configure_gl has set MUJOCO_GL
    from models import MODEL_VARIANTS  # noqa: PLC0415

    if name not in MODEL_VARIANTS:
        raise UsageError(f"unknown model '{name}'; choose from {', '.join(MODEL_VARIANTS)}")
    return MODEL_VARIANTS[name]


if __name__ == "__main__":
    sys.exit(cli_main(main))
