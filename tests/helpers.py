"""What many test modules share: `rig` run as a user runs it, in a child process.

Every child starts with SIGINT at its default action. A test run started in the background (`nohup make test &`)
inherits SIGINT ignored, and so would each `rig` it starts (POSIX keeps an ignored signal ignored across exec,
and `rig` keeps it so, as a background job should): its Ctrl-C tests would then play to the end.
"""
from __future__ import annotations

import functools
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RIG = (sys.executable, "-m", "rig.cli")
TIMEOUT_S = 600  # generous: a whole CLI run on a busy machine

# A rogue's writer can take seconds to be matched with the game's reader (a participant already on the domain is
# found at its next announcement, up to 3 s apart), and a short session on an idle machine plays ~750 ticks a
# second: 4-8 rallies can be over before any of its commands reached the game. Sessions that must show what a
# foreign participant did (the game's own refusals, the recorder naming a foreign publisher: 3 rallies beside 60
# idle participants were over before the recorder's graph showed the one that publishes, once) are long enough
# for the match to happen.
REFUSAL_EPISODES = 30


def default_sigint() -> None:
    """In the child, before exec: SIGINT raises KeyboardInterrupt there, whatever this process inherited."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def rig(*args, cwd=ROOT, timeout=TIMEOUT_S, **kw) -> subprocess.CompletedProcess:
    """`rig ARGS...` to its end: returncode, stdout and stderr (text)."""
    return subprocess.run([*RIG, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          preexec_fn=default_sigint, **kw)


def rig_process(*args, cwd=ROOT, **kw) -> subprocess.Popen:
    """`rig ARGS...` started, stdout and stderr merged into one text pipe (unless given), e.g. to send it a signal."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.STDOUT)
    return subprocess.Popen([*RIG, *map(str, args)], text=True, cwd=cwd, preexec_fn=default_sigint, **kw)


def python_process(*args, cwd=ROOT, **kw) -> subprocess.Popen:
    """`python ARGS...` (this interpreter) started as rig_process starts `rig`."""
    return subprocess.Popen([sys.executable, *map(str, args)], text=True, cwd=cwd, preexec_fn=default_sigint, **kw)


@functools.lru_cache(maxsize=None)
def cl_sdk_skip_reason() -> str:
    """Why a test of tests/cl_sdk/ skips in this interpreter (no `import cl`), and where it runs instead: under
    the Python that has cl-sdk (.venv-cl, `make setup-cl`), as tests/test_cl_sdk_suite.py, if there is one."""
    from rig.cl_python import ClUnavailable, cl_python

    here = f"cl-sdk is not importable in this Python {sys.version_info.major}.{sys.version_info.minor}"
    try:
        python = cl_python()
    except ClUnavailable as exc:
        return f"{here}, and no Python >= 3.12 with cl-sdk was found ({exc}): tests/cl_sdk/ does not run"
    return f"{here}: tests/test_cl_sdk_suite.py runs tests/cl_sdk/ under {python}"


def rig_main(*args) -> subprocess.CompletedProcess:
    """`rig ARGS...` called in this process (rig.cli.main), its output captured: for the argument errors, which
    fail before anything starts, at a fraction of a child's start-up. Same result shape as rig()."""
    import contextlib
    import io

    from rig.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's errors (2), and `rig <cmd>: error: ...` (1, its text on stderr)
            if isinstance(exc.code, str):
                print(exc.code, file=sys.stderr)
                code = 1
            else:
                code = exc.code or 0
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())
