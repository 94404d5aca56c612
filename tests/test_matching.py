"""The game's start condition over real DDS (rig_interfaces.matching): a stranger doing what a role does fills no
role, a stranger's reader matched first does not stand in for the encoder's, and a stranger's reader that can
never match does not hold the start back.

Found in CI: with a stranger reading /pong/state, the game was matched with "2 readers" (the recorder and the
stranger) before the encoder, so tick 0's state was lost and every pulse of the session came one tick late.
The nodes below live in one process (each its own participant); only their endpoints matter."""
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("graph_ok")
ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rig_interfaces import contract as c
from rig_interfaces.matching import every_role_filled, start_blockers
from rig_interfaces.qos import reader_qos, rig_qos

rclpy.init()
keep = []

def node(name, subscribes=(), publishes=(), reader=None):
    n = rclpy.create_node(name)
    subs = [n.create_subscription(c.import_type(t), t, lambda m: None, reader or reader_qos()) for t in subscribes]
    pubs = [n.create_publisher(c.import_type(t), t, rig_qos()) for t in publishes]
    keep.append(n)
    return n, subs, pubs

def until(condition, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return False

game, (cmd_sub,), (state_pub,) = node("pong_game", [c.CMD_TOPIC], [c.STATE_TOPIC])
start = lambda: every_role_filled(game, state_pub, cmd_sub, "agent")
node("recorder", [c.STATE_TOPIC, c.EVENT_TOPIC, c.FRAME_TOPIC, c.CMD_TOPIC])
node("agent", [c.FRAME_TOPIC], [c.CMD_TOPIC])
node("stranger", [c.STATE_TOPIC], [c.FRAME_TOPIC])  # does what the encoder does
seen = lambda name: name in {i.node_name for i in game.get_subscriptions_info_by_topic(c.STATE_TOPIC)}
ok = until(lambda: state_pub.get_subscription_count() >= 2 and seen("stranger") and seen("recorder")
           and cmd_sub.get_publisher_count() >= 1)
print("stranger matched", ok, flush=True)
print("starts without the encoder", any(start() for _ in range(25) if not time.sleep(0.02)), flush=True)
print("blocked by", start_blockers(game, state_pub, cmd_sub, "agent"), flush=True)
node("stim_encoder", [c.STATE_TOPIC], [c.FRAME_TOPIC])
print("starts with the encoder", until(start), flush=True)
never = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node("stranger_never_matched", [c.STATE_TOPIC], reader=never)  # asks a durability the game's writer lacks
until(lambda: seen("stranger_never_matched"))
print("starts beside a reader that cannot match", all(start() for _ in range(25) if not time.sleep(0.02)),
      flush=True)
"""


def test_the_game_starts_only_matched_with_the_sessions_own_nodes():
    from rig_interfaces.dds import lease_domain, loopback_env

    with lease_domain() as lease:
        env = dict(loopback_env(lease.domain_id), PYTHONPATH=str(ROOT))
        done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300,
                              env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["stranger matched True", "starts without the encoder False",
                                        "blocked by [\"no stim_encoder doing the encoder's part\"]",
                                        "starts with the encoder True",
                                        "starts beside a reader that cannot match True"], done
