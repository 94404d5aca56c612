"""--agent external with the example bridge (examples/minimal_bridge.py: plain rclpy, nothing from this project):
the rig prints the environment to join its graph, the bridge plays, the session is complete and names it."""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from helpers import python_process, rig_process

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("graph_ok")


def start_external_session(out, *extra):
    rig = rig_process("run", "--agent", "external", "--minutes", "0.3", "--no-progress", "--out", out, *extra)
    lines = []
    for line in rig.stdout:  # the instructions come before the session starts
        lines.append(line)
        if line.startswith("  env "):
            return rig, dict(item.split("=", 1) for item in line.split()[1:]), lines
    rig.wait(10)
    raise AssertionError("rig run printed no environment for the external agent:\n" + "".join(lines))


UNSIGNED = [  # the example bridge as one that neither checks frames nor signs its commands
    ("kind = authentic_kind(self.frame_key, \"/stim/frame\", frame, self.last_frame_seq)",
     "kind = frame.header.frame_id.split('|')[0]"),
    ("        cmd.header.frame_id = f\"motor|", "        # cmd.header.frame_id = f\"motor|")]


def run_bridge(env, name="bridge", unsigned=False):
    script = ROOT / "examples" / "minimal_bridge.py"
    if name != "bridge" or unsigned:  # the same bridge under another name: a foreigner; or one that does not sign
        code = script.read_text().replace('super().__init__("bridge")', f'super().__init__("{name}")')
        for old, new in UNSIGNED if unsigned else ():
            assert old in code
            code = code.replace(old, new)
        script = Path(env["_tmp"]) / "changed_bridge.py"
        script.write_text(code)
    env = {k: v for k, v in env.items() if k != "_tmp"}


    return python_process(script, env=dict(os.environ, **env), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def finish(rig, bridge):
    out, _ = rig.communicate(timeout=180)
    bridge.send_signal(signal.SIGINT)
    bridge.wait(10)
    return out


def test_the_example_bridge_plays_a_complete_session(tmp_path):
    assert len((ROOT / "examples" / "minimal_bridge.py").read_text().splitlines()) < 120  # authentication included
    rig, env, printed = start_external_session(tmp_path / "run")
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"].isdigit()
    assert "start node 'bridge'" in "".join(printed)
    time.sleep(0.5)
    out = finish(rig, run_bridge(env))
    assert rig.returncode == 0, out
    assert "COMPLETE" in out and "CONTAMINATED" not in out
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["config"]["agent"] == "external" and metrics["config"]["external_node"] == "bridge"
    counts = metrics["message_counts"]
    assert counts["/paddle/cmd"] > 100  # it answered the session's rally ticks
    assert metrics["game_end_statistics"]["timeouts"] == 0  # every tick was answered in time


def test_a_bridge_under_an_undeclared_name_is_foreign_and_never_plays(tmp_path):
    """The declared node never comes; an impostor doing its part does. The game does not start with it (a role is
    filled only by the session's own node: rig_interfaces.matching), the startup ends the session saying what
    the game waited for, and the recorder names the impostor."""
    rig, env, _ = start_external_session(tmp_path / "run", "--external-node", "cl_bridge", "--lockstep-timeout",
                                         "0.2", "--startup-timeout", "15")
    out = finish(rig, run_bridge(dict(env, _tmp=str(tmp_path)), name="impostor"))
    assert rig.returncode == 3 and "/impostor on /paddle/cmd" in out, out
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["status"].startswith("the graph did not connect within 15 s (the game waits for: no cl_bridge "
                                        "doing the agent's part"), metrics["status"]
    assert "session starts" not in (tmp_path / "run" / "logs" / "pong_game.log").read_text()


def test_a_bridge_that_does_not_sign_is_refused_in_one_line(tmp_path):
    rig, env, printed = start_external_session(tmp_path / "run", "--lockstep-timeout", "0.5")
    keys = env["RIG_SESSION_KEYS"]
    assert oct(os.stat(keys).st_mode & 0o777) == "0o600" and oct(os.stat(os.path.dirname(keys)).st_mode & 0o777) == "0o700"
    out = finish(rig, run_bridge(dict(env, _tmp=str(tmp_path)), unsigned=True))
    assert rig.returncode == 3 and "CONTAMINATED" in out, out  # unsigned commands arrived: whose, nobody knows
    assert "status:  CONTAMINATED - refused: the external bridge's commands are unsigned" in out and "--unauthenticated-bridge" in out, out
    assert not os.path.exists(keys)  # the key file goes with the session


def test_an_unsigned_bridge_plays_only_under_the_opt_in_and_never_completes(tmp_path):
    rig, env, _ = start_external_session(tmp_path / "run", "--unauthenticated-bridge")
    out = finish(rig, run_bridge(dict(env, _tmp=str(tmp_path)), unsigned=True))
    assert rig.returncode == 4 and "UNAUTHENTICATED" in out, out
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["authenticated"] is False and metrics["message_counts"]["/paddle/cmd"] > 100
