"""Offscreen rendering: single frames, frame sequences, MP4 video, footstep markers.

The OpenGL backend is set up by testbed.sim.gl_backend, which this module imports first: importing
it sets ``MUJOCO_GL=egl`` and ``PYOPENGL_PLATFORM=egl`` when they are unset (an existing
``MUJOCO_GL`` is kept), and MuJoCo is imported lazily inside the functions. A command-line entry
point must therefore run

    from testbed.sim import gl_backend
    # before anything imports mujoco (models, testbed.sim.scene, ...)
    gl_backend.configure_gl(probe=True)

first. Every renderer here raises ``testbed.sim.gl_backend.RenderError`` (a one-line message) when
no backend works, which a CLI can turn into a warning and carry on without video.

Processes that render in parallel must be started with the ``spawn`` method and build their own
renderer.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import imageio_ffmpeg
import numpy as np

from testbed.runner.atomic import is_storage_error, replacing
from testbed.sim.gl_backend import RenderError, one_line, require_gl  # sets MUJOCO_GL on import

# Imported inside the functions: mujoco and testbed.sim.scene (which imports it), after a CLI's
# configure_gl has chosen MUJOCO_GL; mediapy, which imports matplotlib (~0.6 s on the bad-input exit
# of python -m testbed.video, which imports this module).
if TYPE_CHECKING:  # pragma: no cover
    import mujoco


def _check_size(model: mujoco.MjModel, width: int, height: int) -> None:
    if width <= 0 or height <= 0 or width % 2 or height % 2:
        raise ValueError(f"frame size must be positive and even (yuv420p), got {width}x{height}")
    bw, bh = model.vis.global_.offwidth, model.vis.global_.offheight
    if width > bw or height > bh:
        raise ValueError(
            f"frame {width}x{height} exceeds the model's offscreen buffer {bw}x{bh} "
            "(<visual><global offwidth offheight>)"
        )


def _camera_id(model: mujoco.MjModel, camera: str | int) -> int:
    """-1 is MuJoCo's free camera."""
    import mujoco  # noqa: PLC0415

    if isinstance(camera, str):
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(
                f"unknown camera '{camera}'; cameras are {', '.join(names) or '(none)'}"
            )
        return cam
    if not -1 <= camera < model.ncam:
        raise ValueError(f"camera id {camera} out of range [-1, {model.ncam})")
    return int(camera)


def _make_renderer(
    model: mujoco.MjModel, width: int, height: int, shadows: bool = True
) -> mujoco.Renderer:
    import mujoco  # noqa: PLC0415

    _check_size(model, width, height)
    require_gl()
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # noqa: BLE001
        raise RenderError(f"cannot create a {width}x{height} renderer: {one_line(err)}") from err
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = (
        shadows  # shadows about double software-GL cost
    )
    return renderer


def render_frame(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    width: int = 640,
    height: int = 480,
    camera: str | int = "track",
    shadows: bool = True,
) -> np.ndarray:
    """Renders one RGB frame (height, width, 3) uint8 of ``data`` as it is (call mj_forward
    first)."""
    cam = _camera_id(model, camera)
    with _make_renderer(model, width, height, shadows) as renderer:
        renderer.update_scene(data, camera=cam)
        return renderer.render()


def render_frames(
    model: mujoco.MjModel,
    states: Iterable[np.ndarray],
    width: int = 640,
    height: int = 480,
    camera: str | int = "track",
    shadows: bool = True,
) -> list[np.ndarray]:
    """Renders a sequence of states with one renderer.

    Args:
        model: the (scene) model.
        states: each either a qpos vector (nq,) or a ``mj_getState(..., mjSTATE_INTEGRATION)``
            vector (which also carries mocap poses, i.e. footstep markers). Kinematics are
            recomputed for each.
        width, height: frame size, px (even).
        camera: camera name or id (-1: free camera).
        shadows: draw shadows (about twice the cost per frame with software GL).

    Returns:
        One (height, width, 3) uint8 array per state.
    """
    import mujoco  # noqa: PLC0415

    cam = _camera_id(model, camera)
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    n_state = mujoco.mj_stateSize(model, spec)
    frames = []
    with _make_renderer(model, width, height, shadows) as renderer:
        for state in states:
            state = np.asarray(state, dtype=float)
            if state.shape == (model.nq,):
                data.qpos[:] = state
            elif state.shape == (n_state,):
                mujoco.mj_setState(model, data, state, spec)
            else:
                raise ValueError(
                    f"state of shape {state.shape}: expected qpos ({model.nq},) or an "
                    f"mjSTATE_INTEGRATION vector ({n_state},)"
                )
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            frames.append(renderer.render())
    return frames


def _set_ffmpeg() -> None:
    import mediapy  # noqa: PLC0415

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def save_video(path: str | os.PathLike, frames: Sequence[np.ndarray], fps: float) -> None:
    """Writes frames as an H.264/yuv420p MP4 through mediapy and imageio-ffmpeg's ffmpeg binary.

    Atomically (testbed.runner.atomic): ffmpeg writes a temporary file beside ``path``, which
    replaces ``path`` only once complete, so a full disk or a killed process never leaves a
    truncated video. Raises ``RenderError`` when ffmpeg fails, or ``OSError(ENOSPC)`` when it failed
    on a full disk.
    """
    import mediapy  # noqa: PLC0415

    if len(frames) == 0:
        raise ValueError("no frames to write")
    _set_ffmpeg()
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    try:
        with replacing(path) as tmp:
            mediapy.write_video(tmp, frames, fps=fps)
    except (OSError, RuntimeError) as err:
        if is_storage_error(err):
            raise
        if _disk_full(folder) or os.strerror(errno.ENOSPC) in str(
            err
        ):  # ffmpeg died on the full disk
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(path)) from None
        raise RenderError(f"ffmpeg could not write {os.fspath(path)}: {one_line(err)}") from None


def _disk_full(folder: str) -> bool:
    try:
        return os.statvfs(folder).f_bavail == 0
    except OSError:
        return False


def read_video(path: str | os.PathLike) -> np.ndarray:
    """Decodes a video to a (frames, height, width, 3) uint8 array.

    ``mediapy.read_video`` (1.2.7) passes ffmpeg's ``-vsync`` option, which ffmpeg 9 (bundled with
    imageio-ffmpeg 0.8) removed (google/mediapy PR #88); on that failure this decodes with
    imageio-ffmpeg.
    """
    import mediapy  # noqa: PLC0415

    _set_ffmpeg()
    try:
        return np.asarray(mediapy.read_video(str(path)))
    except RuntimeError as err:
        if "vsync" not in str(err):
            raise

    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(buf, dtype=np.uint8).reshape(height, width, 3) for buf in reader]
    return np.stack(frames) if frames else np.zeros((0, height, width, 3), np.uint8)


class VideoRecorder:
    """Collects frames at a fixed rate in simulation time and writes them as an MP4.

    Usage::

        rec = VideoRecorder(model, width=1280, height=720, fps=30, camera="track")
        # after mj_forward / each mj_step; renders only when a frame is due
        rec.capture(data)
        ...
        rec.save("out/trial.mp4")
        rec.close()                  # or use it as a context manager

    A frame is taken at the first ``capture`` in each frame period
    ``[t0 + k / fps, t0 + (k + 1) / fps)`` (t0: sim time of the first call), so a 1 s run captured
    every physics step gives ``fps`` frames (plus one if t = t0 + 1 s itself is captured). Periods
    without any ``capture`` call are skipped, not filled. ``shadows=False`` about halves the cost
    per frame with software GL.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 1280,
        height: int = 720,
        fps: float = 30,
        camera: str | int = "track",
        shadows: bool = True,
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        self.model = model
        self.width, self.height, self.fps = width, height, float(fps)
        self._camera = _camera_id(model, camera)
        self._renderer = _make_renderer(model, width, height, shadows)
        self.frames: list[np.ndarray] = []
        self._t0: float | None = None
        self._next_period = 0  # index of the first frame period not yet captured

    def capture(self, data: mujoco.MjData, force: bool = False) -> bool:
        """Renders a frame if one is due at ``data.time`` (or if ``force``); returns whether it
        did."""
        if self._renderer is None:
            raise RenderError("VideoRecorder is closed")
        if self._t0 is None:
            self._t0 = data.time
        period = int((data.time - self._t0) * self.fps + 1e-6)
        if not force and period < self._next_period:
            return False
        self._next_period = max(period, self._next_period - 1) + 1
        self._renderer.update_scene(data, camera=self._camera)
        self.frames.append(self._renderer.render())
        return True

    def save(self, path: str | os.PathLike) -> None:
        """Writes the captured frames to ``path`` (MP4)."""
        save_video(path, self.frames, self.fps)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def set_footstep_markers(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    positions: np.ndarray,
    yaws: np.ndarray | None = None,
) -> int:
    """Places the footstep marker mocap bodies ``footstep_0..`` (visual only; no effect on
    dynamics).

    Args:
        model, data: the scene model and its data.
        positions: (k, 2) or (k, 3) marker centres, m; z defaults to resting on the floor. k may be
            less than the number of markers; the rest are parked out of sight.
        yaws: optional (k,) marker headings, rad.

    Returns:
        The number of markers placed.
    """

    from testbed.sim import scene  # noqa: PLC0415

    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    if positions.size == 0:
        positions = positions.reshape(0, 3)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3):
        raise ValueError(f"positions must be (k, 2) or (k, 3), got shape {positions.shape}")
    ids = _marker_mocap_ids(model)
    k = positions.shape[0]
    if k > len(ids):
        raise ValueError(f"{k} footsteps but the model has {len(ids)} footstep markers")
    yaws = np.zeros(k) if yaws is None else np.asarray(yaws, dtype=float).reshape(k)
    for i, mocap in enumerate(ids):
        if i < k:
            z = positions[i, 2] if positions.shape[1] == 3 else scene.MARKER_SIZE[2]
            data.mocap_pos[mocap] = (positions[i, 0], positions[i, 1], z)
            data.mocap_quat[mocap] = (np.cos(yaws[i] / 2), 0.0, 0.0, np.sin(yaws[i] / 2))
        else:
            data.mocap_pos[mocap] = scene.MARKER_PARK
            data.mocap_quat[mocap] = (1.0, 0.0, 0.0, 0.0)
    return k


def _marker_mocap_ids(model: mujoco.MjModel) -> list[int]:
    """Mocap ids of ``footstep_0``, ``footstep_1``, ... (consecutive names, from 0)."""
    import mujoco  # noqa: PLC0415

    ids = []
    while True:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"footstep_{len(ids)}")
        if body < 0 or model.body_mocapid[body] < 0:
            return ids
        ids.append(int(model.body_mocapid[body]))
