"""OpenGL backend for MuJoCo's offscreen rendering: ``MUJOCO_GL`` set-up, a subprocess probe, OSMesa
fallback.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported
(dm_control the same, when ``dm_control.mjcf`` is). So this module imports no MuJoCo at module
level: importing it (or testbed.sim.render, which imports it first) sets ``MUJOCO_GL=egl`` and
``PYOPENGL_PLATFORM=egl`` when they are unset (an existing ``MUJOCO_GL`` is kept). A command-line
entry point must therefore run

    from testbed.sim import gl_backend
    # before anything imports mujoco (models, testbed.sim.scene, ...)
    gl_backend.configure_gl(probe=True)

first (importing it is enough for processes that only simulate; testbed.runner.pool does).
``MUJOCO_GL`` set to a value that MuJoCo or dm_control does not know (``MUJOCO_GL=bogus``) would
make ``import mujoco`` itself fail, and with it every trial, although trials need no GL: such a
value is replaced by ``disable`` (physics only) and only rendering fails, with a message that names
the value and the valid ones. ``probe=True`` tries EGL in a subprocess and falls back to OSMesa
(with a notice) when EGL does not work. ``gl_backend_available()`` checks the backend in this
process and prints ``GL_RENDERER`` once per run; ``require_gl()`` raises ``RenderError`` (a one-line
message) when no backend works, which a CLI can turn into a warning and carry on without video.
testbed.sim.render re-exports all of these.
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

DEFAULT_BACKEND = "egl"
FALLBACK_BACKEND = "osmesa"
_PYOPENGL_PLATFORM = {"egl": "egl", "osmesa": "osmesa"}  # glfw/glx: leave PyOpenGL's default
_PROBE_TIMEOUT = 60.0  # s, for the subprocess probe of a backend
_GL_PRESET = "MUJOCO_GL" in os.environ  # chosen by the user (or a test conftest) before this import
VALID_BACKENDS = (
    "egl",
    "osmesa",
    "glfw",
)  # known to both MuJoCo and dm_control (which the scene imports)
_DISABLED = ("disable", "disabled", "off", "false", "0")  # physics only, for both
_invalid_gl: str | None = None  # an unknown MUJOCO_GL given by the user, replaced by "disable"

_PROBE_CODE = """
import mujoco
from OpenGL import GL
xml = '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>'
m = mujoco.MjModel.from_xml_string(xml)
d = mujoco.MjData(m)
with mujoco.Renderer(m, 16, 16) as r:
    r.update_scene(d)
    r.render()
    r._gl_context.make_current()
    print(GL.glGetString(GL.GL_RENDERER).decode())
"""


class RenderError(RuntimeError):
    """No OpenGL backend works, or rendering failed; the message is one line."""


def configure_gl(backend: str | None = None, probe: bool = False) -> str:
    """Sets ``MUJOCO_GL`` and ``PYOPENGL_PLATFORM``; call before the first ``import mujoco``.

    Args:
        backend: "egl", "osmesa", "glfw", ...; None keeps an existing ``MUJOCO_GL`` or sets "egl".
        probe: when True, and ``MUJOCO_GL`` was neither given nor preset, and MuJoCo is not imported
            yet, try the backend in a subprocess and fall back to OSMesa (printing a notice) if it
            fails.

    Returns:
        The backend now in ``MUJOCO_GL``. Once MuJoCo is imported, changing it has no effect in this
        process (a notice is printed when asked to).
    """
    global _invalid_gl
    chosen_by_user = backend is not None or _GL_PRESET
    if backend is not None:
        if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL") != backend:
            print(
                f"[render] notice: mujoco is already imported; MUJOCO_GL={backend} takes effect "
                "only in new processes",
                file=sys.stderr,
            )
        os.environ["MUJOCO_GL"] = backend
    backend = os.environ.setdefault("MUJOCO_GL", DEFAULT_BACKEND).strip().lower()
    if backend not in VALID_BACKENDS + _DISABLED and "mujoco" not in sys.modules:
        _invalid_gl = os.environ["MUJOCO_GL"]
        backend = os.environ["MUJOCO_GL"] = (
            "disable"  # else `import mujoco` raises, and every trial with it
        )
    elif backend in VALID_BACKENDS:
        os.environ["MUJOCO_GL"] = (
            backend  # dm_control compares the value as given ("EGL" fails there)
        )
    if backend in _PYOPENGL_PLATFORM:
        os.environ.setdefault("PYOPENGL_PLATFORM", _PYOPENGL_PLATFORM[backend])
    if probe and not chosen_by_user and "mujoco" not in sys.modules:
        ok, info = _probe_subprocess(backend)
        if not ok and backend != FALLBACK_BACKEND:
            ok_fb, info_fb = _probe_subprocess(FALLBACK_BACKEND)
            if ok_fb:
                print(
                    f"[render] notice: MUJOCO_GL={backend} does not work ({info}); falling back to "
                    f"{FALLBACK_BACKEND} ({info_fb})",
                    file=sys.stderr,
                )
                backend = FALLBACK_BACKEND
                os.environ["MUJOCO_GL"] = backend
                os.environ["PYOPENGL_PLATFORM"] = _PYOPENGL_PLATFORM[backend]
    return backend


def _probe_subprocess(backend: str) -> tuple[bool, str]:
    """Renders a tiny model with ``backend`` in a fresh interpreter; returns (ok, GL_RENDERER or
    error)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend in _PYOPENGL_PLATFORM:
        env["PYOPENGL_PLATFORM"] = _PYOPENGL_PLATFORM[backend]
    else:
        env.pop("PYOPENGL_PLATFORM", None)
    try:
        res = subprocess.run(
            [sys.executable, "-c", _PROBE_CODE],
            env=env,
            capture_output=True,
            text=True,
            timeout=_PROBE_TIMEOUT,
        )
    except (OSError, subprocess.TimeoutExpired) as err:
        return False, one_line(err)
    if res.returncode == 0 and res.stdout.strip():
        return True, res.stdout.strip().splitlines()[-1]
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    return False, (lines[-1] if lines else f"exit status {res.returncode}") + _library_hint(backend)


def _library_hint(backend: str) -> str:
    """A hint when the backend's system library is missing (PyOpenGL's errors do not say so)."""
    lib = {"egl": "EGL", "osmesa": "OSMesa"}.get(backend)
    pkg = {"egl": "libegl1", "osmesa": "libosmesa6"}.get(backend)
    if lib and ctypes.util.find_library(lib) is None:
        return f" (lib{lib} not found; e.g. apt-get install {pkg})"
    return ""


def one_line(err: BaseException | str) -> str:
    """An error as one line of at most 300 characters (an exception's type name first)."""
    text = " ".join(str(err).split())
    if isinstance(err, BaseException):
        text = f"{type(err).__name__}: {text}"
    return text[:300]


_backend_status: tuple[bool, str, str] | None = None


def gl_backend_available() -> tuple[bool, str, str]:
    """Checks, once per process, that offscreen rendering works here.

    Returns:
        (ok, backend, renderer): ``renderer`` is the ``GL_RENDERER`` string when ok, else a one-line
        reason (naming OSMesa as the way out when it works in a fresh process). Prints the result
        once per run.
    """
    global _backend_status
    if _backend_status is not None:
        return _backend_status
    if "mujoco" not in sys.modules:
        configure_gl(probe=True)
    backend = os.environ.get("MUJOCO_GL", "")
    if _invalid_gl is not None or backend in _DISABLED:
        given = _invalid_gl if _invalid_gl is not None else backend
        reason = (
            f"MUJOCO_GL={given!r} is "
            f"{'not a known backend' if _invalid_gl is not None else 'set to disable GL'} (valid: "
            f"{', '.join(VALID_BACKENDS)}); trials ran without GL"
        )
        _backend_status = (False, given, reason)
        print(f"[render] no offscreen rendering: {reason}", file=sys.stderr)
        return _backend_status
    try:
        # after configure_gl has set MUJOCO_GL (module doc)
        import mujoco  # noqa: PLC0415
        from OpenGL import GL  # noqa: PLC0415

        m = mujoco.MjModel.from_xml_string(
            '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>'
        )
        with mujoco.Renderer(m, 16, 16) as r:
            r.update_scene(mujoco.MjData(m))
            r.render()
            r._gl_context.make_current()
            renderer = GL.glGetString(GL.GL_RENDERER).decode()
        _backend_status = (True, backend, renderer)
        print(f"[render] MUJOCO_GL={backend} GL_RENDERER={renderer}", file=sys.stderr)
    except Exception as err:  # noqa: BLE001 - any failure means "no rendering here"
        reason = f"MUJOCO_GL={backend} failed: {one_line(err)}{_library_hint(backend)}"
        if backend != FALLBACK_BACKEND:
            ok_fb, info_fb = _probe_subprocess(FALLBACK_BACKEND)
            reason += (
                f"; {FALLBACK_BACKEND} works in a fresh process ({info_fb}): set "
                f"MUJOCO_GL={FALLBACK_BACKEND}"
                if ok_fb
                else f"; {FALLBACK_BACKEND} fails too ({info_fb})"
            )
        _backend_status = (False, backend, reason)
        print(f"[render] no offscreen rendering: {reason}", file=sys.stderr)
    return _backend_status


def require_gl() -> str:
    """Returns the ``GL_RENDERER`` string, or raises ``RenderError`` when no backend works."""
    ok, _, info = gl_backend_available()
    if not ok:
        raise RenderError(f"offscreen rendering unavailable: {info}")
    return info


configure_gl()  # environment defaults only; mujoco is not imported here
