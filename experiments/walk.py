"""Walk the full-body biped and report how it went, as one JSON line at the end.

    python -m experiments.walk --vx 0.3 --vy 0 --seconds 60 [--dmax 0.2] [--seed 0] [--video walk.mp4]

Reports ``fell``, ``seconds_walked``, ``mean_velocity`` (COM, last third), the RMS of the measured
pre-impact ``[c, v]`` against the exact HLIP prediction per axis (``rms_residual_c``/``_v`` are the worst
axis; ``..._xy`` give both), and the real-time factor.

``--video FILE`` renders the walk offscreen (EGL, OSMesa as the fallback) on the scene model
(``testbed.scene``: obstacle, checker floor, tracking camera) to an MP4 at 30 frames/s, with the planned
footstep (the controller's current swing target) and the last landed footsteps drawn as green markers
(visual only; the physics is that of the robot-only model). If rendering fails, a one-line warning is
printed, the walk is still simulated and its JSON printed, and the exit status is 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np

from testbed.validation import UsageError, check_dmax, cli_main

VIDEO_SIZE = (960, 540)  # px
VIDEO_FPS = 30
EXIT_VIDEO = 2  # the walk ran and its numbers are printed, but the video could not be made


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m experiments.walk", description=__doc__.split("\n")[0])
    p.add_argument("--vx", type=float, default=0.0, help="desired forward velocity, m/s")
    p.add_argument("--vy", type=float, default=0.0, help="desired lateral velocity, m/s")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated time, s")
    p.add_argument("--dmax", type=float, default=0.0,
                   help="push size: radius of the COM velocity change per step, m/s (0: no pushes)")
    p.add_argument("--seed", type=int, default=0, help="seed of the push sequence")
    p.add_argument("--ankle", action="store_true",
                   help="release the centre of pressure (ankle strategy) instead of holding it")
    p.add_argument("--model", default="nominal", help="leg-mass variant: light, nominal, heavy")
    p.add_argument("--video", default=None, help="write an MP4 of the walk to this file")
    p.add_argument("--video-size", type=int, nargs=2, default=list(VIDEO_SIZE), metavar=("W", "H"),
                   help="video frame size, px (even, at most 1280x720)")
    p.add_argument("--camera", default="track", help="scene camera: track (follows the robot) or overview")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.video:
        from testbed import render

        render.configure_gl(probe=True)  # before anything imports mujoco
    from controllers.walking import WalkConfig
    from models import load_variant
    from testbed.walk import WalkSpec, mean_velocity, run_walk, step_residuals

    check_dmax(args.dmax, allow_zero=True)
    if not (np.isfinite(args.seconds) and args.seconds > 0):
        raise UsageError(f"--seconds must be positive, got {args.seconds}")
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
        print(f"warning: no video ({type(video_error).__name__}: {' '.join(str(video_error).split())[:300]})",
              file=sys.stderr)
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
    print(json.dumps(report))
    return EXIT_VIDEO if video_error is not None else 0


class _Video:
    """Scene model, recorder and footstep markers for ``--video`` (physics identical to the robot model)."""

    N_LANDED = 5  # landed footsteps drawn besides the current stance foot and the planned one

    def __init__(self, args, leg_mass_scale: float):
        from testbed.render import VideoRecorder
        from testbed.scene import build_scene

        width, height = args.video_size
        self.model = build_scene(leg_mass_scale=leg_mass_scale)
        self.recorder = VideoRecorder(self.model, width, height, VIDEO_FPS, camera=args.camera)

    def on_tick(self, data, controller) -> None:
        from testbed.render import set_footstep_markers

        steps = [e.landed_xy for e in controller.events[-self.N_LANDED:]]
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


def _variant_scale(name: str) -> float:
    from models import MODEL_VARIANTS
    if name not in MODEL_VARIANTS:
        raise UsageError(f"unknown model '{name}'; choose from {', '.join(MODEL_VARIANTS)}")
    return MODEL_VARIANTS[name]


if __name__ == "__main__":
    sys.exit(cli_main(main))
