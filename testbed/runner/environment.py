"""The software a run's trials come from, recorded in its metadata (`testbed.runner.run_folder`).

The walks are chaotic once pushes make the robot fall: the same seed gives the same trial only with
the same code, package builds and, for numpy's CPU-dispatched kernels, the same processor. A run
records here what it ran with, and a resume that would add trials made by other packages is
refused (`testbed.runner.run_folder.prepare`).
"""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path

PACKAGES = ("mujoco", "numpy", "scipy", "osqp", "dm-control")  # the ones the trials compute with


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


def _cpu() -> str:
    """The processor's model name (Linux), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment() -> dict:
    """``{"python", "packages": {name: version}, "machine", "cpu"}`` of this process. With the Ray
    backend it is the driver's; the workers are required to have the same packages by the
    cluster's set-up, not checked here."""
    return {
        "python": platform.python_version(),
        "packages": {name: _version(name) for name in PACKAGES},
        "machine": platform.machine(),
        "cpu": _cpu(),
    }


def software_change(stored: dict | None, current: dict) -> str | None:
    """What differs between a stored run's software and this process's (python or a package), in
    words, or None when nothing does or the stored run predates the record. The processor is
    recorded, not compared."""
    if not isinstance(stored, dict):
        return None
    changes = []
    if stored.get("python") != current["python"]:
        changes.append(f"python {current['python']} (stored {stored.get('python')})")
    old = stored.get("packages") if isinstance(stored.get("packages"), dict) else {}
    for name, version in current["packages"].items():
        if old.get(name) != version:
            changes.append(f"{name} {version} (stored {old.get(name, 'not recorded')})")
    return ", ".join(changes) or None
