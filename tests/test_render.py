"""Offscreen rendering of the scene, MP4 writing, footstep markers (skipped only without any GL
backend)."""

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import models
from testbed.sim import gl_backend, render, scene


@pytest.fixture(scope="module")
def gl():
    ok, backend, info = gl_backend.gl_backend_available()
    if not ok:
        pytest.skip(f"no OpenGL backend for offscreen rendering ({backend}): {info}")
    return info


@pytest.fixture(scope="module")
def scene_model():
    return scene.build_scene()


def _stand(m):
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(models.STAND_KEY).id)
    mujoco.mj_forward(m, d)
    return d


def test_configure_gl_respects_existing_backend(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    assert gl_backend.configure_gl() == "osmesa"
    assert os.environ["PYOPENGL_PLATFORM"] == "osmesa"


def test_render_frame_not_blank(gl, scene_model):
    m = scene_model
    d = _stand(m)
    img = render.render_frame(m, d, 320, 240, "track")
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert img.std() > 10
    # The robot is in view: moving it out of the way changes the picture.
    away_qpos = d.qpos.copy()
    away_qpos[2] = -5.0  # below the floor
    here, away = render.render_frames(m, [d.qpos, away_qpos], 320, 240, "track")
    assert np.abs(here.astype(int) - away.astype(int)).sum(axis=2).astype(bool).mean() > 0.002


def test_markers_visible(gl, scene_model):
    m = scene_model
    d = _stand(m)
    before = render.render_frame(m, d, 320, 240, "overview")
    assert render.set_footstep_markers(m, d, [(0.6, 0.6), (0.9, 0.5)], yaws=[0.5, 0.5]) == 2
    mujoco.mj_forward(m, d)
    after = render.render_frame(m, d, 320, 240, "overview")
    assert np.any(before != after)
    np.testing.assert_allclose(d.mocap_pos[0], (0.6, 0.6, scene.MARKER_SIZE[2]))
    np.testing.assert_allclose(d.mocap_pos[2], scene.MARKER_PARK)
    with pytest.raises(ValueError, match="footstep markers"):
        render.set_footstep_markers(m, d, np.zeros((m.nmocap + 1, 2)))


def test_video_one_second(gl, scene_model, tmp_path):
    m = scene_model
    d = _stand(m)
    fps = 15
    with render.VideoRecorder(
        m, width=160, height=120, fps=fps, camera="track", shadows=False
    ) as rec:
        rec.capture(d)
        while d.time < 1.0 - 1e-9:
            mujoco.mj_step(m, d)
            if d.time < 1.0 - 1e-9:
                rec.capture(d)
        assert len(rec.frames) == fps
        path = tmp_path / "one_second.mp4"
        rec.save(path)
    video = render.read_video(
        path
    )  # mediapy.read_video, or imageio-ffmpeg where ffmpeg 9 breaks it
    assert video.shape == (fps, 120, 160, 3)
    assert video.std() > 10


def test_render_frames_qpos_and_state(gl, scene_model):
    m = scene_model
    d = _stand(m)
    render.set_footstep_markers(m, d, [(0.3, 0.3)])
    state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    frames = render.render_frames(
        m, [d.qpos.copy(), state], width=160, height=120, camera="overview"
    )
    assert len(frames) == 2 and frames[0].shape == (120, 160, 3)
    assert np.any(frames[0] != frames[1])  # the state carries the marker, the bare qpos does not
    with pytest.raises(ValueError, match="expected qpos"):
        render.render_frames(m, [np.zeros(3)], width=160, height=120)


def test_argument_errors(scene_model):
    m = scene_model
    with pytest.raises(ValueError, match="even"):
        render.render_frame(m, mujoco.MjData(m), 321, 240)
    with pytest.raises(ValueError, match="offscreen buffer"):
        render.render_frame(m, mujoco.MjData(m), 1920, 1080)
    with pytest.raises(ValueError, match="unknown camera 'nope'; cameras are overview, track"):
        render.render_frame(m, mujoco.MjData(m), 320, 240, "nope")
    assert issubclass(gl_backend.RenderError, RuntimeError)


def test_no_backend_raises_render_error():
    """With EGL broken (no vendor library) and no OSMesa, rendering raises a one-line
    RenderError."""
    code = (
        "from testbed.sim import gl_backend, render\n"
        "ok, backend, info = gl_backend.gl_backend_available()\n"
        "import mujoco\n"
        "m = mujoco.MjModel.from_xml_string('<mujoco/>')\n"
        "try:\n"
        "    render.VideoRecorder(m, 16, 16, camera=-1)\n"
        "except gl_backend.RenderError as err:\n"
        "    assert not ok and '\\n' not in str(err), err\n"
        "    print('RENDER_ERROR', err)\n"
        "else:\n"
        "    assert ok\n"
        "    print('RENDERED')\n"
    )
    env = dict(
        os.environ,
        MUJOCO_GL="egl",
        PYOPENGL_PLATFORM="egl",
        __EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/egl_vendor.json",
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    assert res.returncode == 0, res.stderr
    # Where some other EGL/OSMesa path still works, rendering simply succeeds.
    assert "RENDER_ERROR offscreen rendering unavailable" in res.stdout or "RENDERED" in res.stdout
