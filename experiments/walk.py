"""Walk the full-body biped and report how it went, as one JSON line at the end.

    python -m experiments.walk --vx 0.3 --vy 0 --seconds 60 [--dmax 0.2] [--seed 0] [--video walk.mp4]

Reports ``fell``, ``seconds_walked``, ``mean_velocity`` (COM, last third), the RMS of the measured
pre-impact ``[c, v]`` against the exact HLIP prediction per axis (``rms_residual_c``/``_v`` are the worst
axis; ``..._xy`` give both), and the real-time factor.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np

from testbed.validation import UsageError, check_dmax, cli_main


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
    return p.parse_args(argv)


def main(argv=None) -> int:
    from models import load_variant
    from testbed.walk import WalkSpec, mean_velocity, run_walk, step_residuals
    from controllers.walking import WalkConfig

    args = parse_args(argv)
    check_dmax(args.dmax, allow_zero=True)
    if not (np.isfinite(args.seconds) and args.seconds > 0):
        raise UsageError(f"--seconds must be positive, got {args.seconds}")
    walk = dataclasses.replace(WalkConfig(), hold_cop=not args.ankle)
    spec = WalkSpec(v_des=(args.vx, args.vy), seconds=args.seconds, dmax=args.dmax, walk=walk)
    rng = np.random.default_rng(np.random.SeedSequence(args.seed))
    recorder, on_tick = None, None
    if args.video:
        from testbed.scene import build_scene
        from testbed.render import VideoRecorder
        model = build_scene(leg_mass_scale=_variant_scale(args.model))
        recorder = VideoRecorder(model)
        on_tick = lambda data, controller: recorder.capture(data)  # noqa: E731
    else:
        model = load_variant(args.model)
    result = run_walk(model, spec, rng, on_tick=on_tick)
    res = step_residuals(result, walk.gait.hlip)
    rms = np.sqrt(np.mean(res**2, axis=0)) if len(res) else np.full(4, np.nan)
    if recorder is not None:
        recorder.save(args.video)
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
        "real_time_factor": round(result.seconds_walked / result.wall_seconds, 2),
    }
    print(json.dumps(report))
    return 0


def _variant_scale(name: str) -> float:
    from models import MODEL_VARIANTS
    if name not in MODEL_VARIANTS:
        raise UsageError(f"unknown model '{name}'; choose from {', '.join(MODEL_VARIANTS)}")
    return MODEL_VARIANTS[name]


if __name__ == "__main__":
    sys.exit(cli_main(main))
