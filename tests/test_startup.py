"""A node process stopped while it is still importing ends quietly (rig_interfaces/startup.py): exit status
128 + SIGINT and no traceback, where Python's default handler leaves a KeyboardInterrupt traceback in the log."""
import signal
import subprocess
import sys

import pytest

from helpers import default_sigint  # a suite started in the background inherits SIGINT ignored: not its children

# stands for a node's module: the guard (or not), then "imports" that the session's end interrupts
NODE_LIKE = """
import os, signal, sys
if sys.argv[1] == "guarded":
    from rig_interfaces.startup import exit_quietly_until_spinning
    exit_quietly_until_spinning()
os.kill(os.getpid(), signal.SIGINT)  # the orchestrator's stop, arriving during the imports below
import json, decimal, fractions  # noqa: E401 (the signal is handled at the next bytecode, here at the latest)
for _ in range(10**7):
    pass
print("the imports finished")
"""


def run_node_like(mode: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NODE_LIKE, mode], capture_output=True, text=True, timeout=120,
                          preexec_fn=default_sigint)


def test_a_guarded_node_stopped_while_importing_exits_quietly():
    done = run_node_like("guarded")
    assert done.returncode == 128 + signal.SIGINT, done
    assert "Traceback" not in done.stderr and "the imports finished" not in done.stdout, done


def test_without_the_guard_the_same_stop_leaves_a_traceback():  # what the guard is for: the test above can fail
    done = run_node_like("bare")
    assert done.returncode != 128 + signal.SIGINT and "KeyboardInterrupt" in done.stderr, done


@pytest.mark.parametrize("module", ["pong_game_node/node.py", "stim_encoder/node.py", "agent_node/node.py",
                                    "recorder/node.py", "cl_bridge/node.py"])
def test_every_node_module_installs_the_guard_before_its_imports(module):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / module).read_text()
    guard = text.index("import rig_interfaces.startup")
    assert guard < text.index("import rclpy" if "import rclpy" in text else "from rclpy")


def handler_after_import(tmp_path, run_as_node: bool) -> str:
    """The SIGINT handler a process has after importing rig_interfaces.startup, as a node's module or not."""
    import os
    from pathlib import Path

    pkg = tmp_path / "some_node_pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    body = "import signal\nimport rig_interfaces.startup\nprint(getattr(signal.getsignal(signal.SIGINT), '__name__', '?'))\n"
    (pkg / "node.py").write_text(body)
    (pkg / "helper.py").write_text(body)
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), root]))
    module = "some_node_pkg.node" if run_as_node else "some_node_pkg.helper"
    done = subprocess.run([sys.executable, "-m", module], capture_output=True, text=True, env=env, timeout=120,
                          preexec_fn=default_sigint)
    assert done.returncode == 0, done
    return done.stdout.strip()


def test_a_node_module_run_as_a_process_gets_the_quiet_exit_and_nothing_else_does(tmp_path):
    assert handler_after_import(tmp_path, run_as_node=True) == "_exit_with_signal_status"
    assert handler_after_import(tmp_path, run_as_node=False) == "default_int_handler"
