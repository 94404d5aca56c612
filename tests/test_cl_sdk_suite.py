"""The tests that need cl-sdk (tests/cl_sdk/) run under the interpreter that has it (Python >= 3.12: `make
setup-cl` builds .venv-cl/), inside this same private network namespace; here they are one test that passes
when that suite passes. Where no such interpreter exists they are skipped, saying why."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def cl_interpreter():
    from rig.cl_python import ClUnavailable, cl_python

    try:
        return cl_python()
    except ClUnavailable as exc:
        pytest.skip(f"no Python >= 3.12 with cl-sdk: {exc}")


@pytest.mark.slow
def test_the_cl_sdk_suite_passes_under_python_312(graph_ok):
    python = cl_interpreter()
    if python == sys.executable:
        pytest.skip("this interpreter has cl-sdk: tests/cl_sdk/ is collected directly")
    run = subprocess.run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(ROOT / "tests" / "cl_sdk")],
                         cwd=ROOT, capture_output=True, text=True, timeout=1200,
                         env=dict(os.environ, PYTHONDONTWRITEBYTECODE="1"))
    tail = "\n".join((run.stdout + run.stderr).splitlines()[-40:])
    assert run.returncode == 0, f"tests/cl_sdk failed under {python}:\n{tail}"
    assert " passed" in run.stdout, tail
