"""Which Python runs the CL bridge. cl-sdk (Cortical Labs' CL API) needs Python >= 3.12 and the project's
default venv may be 3.11, so the bridge node can run in its own interpreter (docs/cl_bridge.md, "Install"):

    1. $RIG_CL_PYTHON, if set (a Python with this project and cl-sdk >= 1.0.0 installed)
    2. this interpreter, if it has cl-sdk (the whole project in one 3.12 venv)
    3. .venv-cl/bin/python beside the project (what `make setup-cl` builds)

Only the package's metadata is read here (`import cl` reads .env files and is slow); the bridge checks the
version again when it opens the device.
"""
from __future__ import annotations

import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Optional

CL_PYTHON_ENV = "RIG_CL_PYTHON"
CL_VENV = Path(__file__).resolve().parents[1] / ".venv-cl"
MIN_CL_SDK = (1, 0, 0)
_PROBE = "import importlib.metadata as m, sys; print(sys.version_info >= (3, 12), m.version('cl-sdk'))"


class ClUnavailable(RuntimeError):
    """No interpreter with cl-sdk >= 1.0.0 on Python >= 3.12: the message says how to get one."""


def _version(text: str):
    return tuple(int(p) for p in text.split(".")[:3] if p.isdigit())


def _usable(python: str) -> Optional[str]:
    """None if `python` has a usable cl-sdk, else why not."""
    try:
        out = subprocess.run([python, "-c", _PROBE], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot run {python}: {exc}"
    if out.returncode != 0:
        return f"{python} has no cl-sdk"
    new_enough, version = out.stdout.split()
    if new_enough != "True":
        return f"{python} is older than Python 3.12"
    if _version(version) < MIN_CL_SDK:
        return f"{python} has cl-sdk {version}; the bridge needs >= 1.0.0"
    return None


def cl_python() -> str:
    """The interpreter that runs cl_bridge.node, or ClUnavailable with a one-line reason and remedy."""
    chosen = os.environ.get(CL_PYTHON_ENV)
    if chosen:
        problem = _usable(chosen)
        if problem:
            raise ClUnavailable(f"${CL_PYTHON_ENV}: {problem}")
        return chosen
    if sys.version_info >= (3, 12):
        try:
            if _version(metadata.version("cl-sdk")) >= MIN_CL_SDK:
                return sys.executable
        except metadata.PackageNotFoundError:
            pass
    venv = CL_VENV / "bin" / "python"
    if venv.exists() and _usable(str(venv)) is None:
        return str(venv)
    raise ClUnavailable("--agent cl needs cl-sdk >= 1.0.0 on Python >= 3.12: run `make setup-cl` "
                        f"(builds {CL_VENV.name}/) or set ${CL_PYTHON_ENV} to such an interpreter")
