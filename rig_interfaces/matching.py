"""When a node's endpoints are matched with the session's own: the game's start condition, and each node's hold of
its first publication.

DDS tells a writer how many readers it is matched with, never which. A stranger's reader on the same topic counts
like the session's own, so "matched with 2 readers" could mean the recorder and a stranger while the encoder was
not matched yet: the game then started, tick 0's state never reached the encoder, the game waited out its lockstep
timeout and every pulse of the session came one tick late (CI, test_forged_well_formed_frames_never_stimulate).
So an endpoint counts as linked only once matched with at least its own readers (or writers) and with as many as
the graph shows on the topic, strangers included; and a role counts as filled only by the session's own node
(the name it runs under, in the root namespace), not by a stranger doing what the role does. An endpoint whose QoS
cannot match (a stranger's reader asking for what the writer does not offer) is not waited for, so a stranger
cannot hold the start back that way either.
"""
from __future__ import annotations

import time
from typing import List

from rig_interfaces import contract as c

# A writer's first samples go only to the readers matched on its side by then: an answer published before the
# recorder's subscription is matched is played by the game but never logged. So a node holds its first
# publication until its readers are matched, or MATCH_WAIT_S passed (the encoder holds its first frames alike).
MATCH_WAIT_S = 5.0
START_REPORT_S = 5.0  # a start held back this long is said in the game's log (start_blockers), then every 5 s


def _can_match(writer_qos, reader_qos) -> bool:
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    try:
        return qos_check_compatible(writer_qos, reader_qos)[0] != QoSCompatibility.ERROR
    except Exception:  # a profile rclpy cannot judge: assume it matches (and is waited for)
        return True


def readers_in_graph(node, pub) -> int:
    """The readers the graph shows on pub's topic whose QoS can match pub's (own and strangers')."""
    return sum(1 for info in node.get_subscriptions_info_by_topic(pub.topic_name)
               if _can_match(pub.qos_profile, info.qos_profile))


def writers_in_graph(node, sub) -> int:
    """The writers the graph shows on sub's topic whose QoS can match sub's (own and strangers')."""
    return sum(1 for info in node.get_publishers_info_by_topic(sub.topic_name)
               if _can_match(info.qos_profile, sub.qos_profile))


def linked_writer(node, pub, own_readers: int) -> bool:
    """Whether pub is matched with at least own_readers readers and with every reader the graph shows."""
    return pub.get_subscription_count() >= max(own_readers, readers_in_graph(node, pub))


def linked_reader(node, sub, own_writers: int) -> bool:
    """Whether sub is matched with at least own_writers writers and with every writer the graph shows."""
    return sub.get_publisher_count() >= max(own_writers, writers_in_graph(node, sub))


def own_node_of(role: c.NodeRole, agent_name: str) -> str:
    """The name the session's node of `role` runs under (the agent role: the rig's agent, the CL bridge, or a
    declared external node)."""
    return agent_name if role == c.NodeRole.AGENT else role.value


def start_blockers(node, state_pub, cmd_sub, agent_name: str = c.NodeRole.AGENT.value) -> List[str]:
    """What keeps the game from starting, in words (empty: it may start): each role (contract.ROLE_ENDPOINTS) not
    yet filled by the session's own node, seen doing what the role does; the state writer not yet linked with the
    encoder, the recorder and every other reader the graph shows; the command reader not yet linked with the
    agent and every other writer. Seen in the graph is not yet matched: the first answer would be lost (and wait
    out a lockstep timeout)."""
    def nodes(infos):
        return {(i.node_namespace, i.node_name) for i in infos}

    blockers = []
    for role, ends in c.ROLE_ENDPOINTS.items():
        sets = [nodes(node.get_subscriptions_info_by_topic(t)) for t in ends.subscribes]
        sets += [nodes(node.get_publishers_info_by_topic(t)) for t in ends.publishes]
        if ("/", own_node_of(role, agent_name)) not in set.intersection(*sets):
            blockers.append(f"no {own_node_of(role, agent_name)} doing the {role.name.lower()}'s part")
    readers, need = state_pub.get_subscription_count(), max(2, readers_in_graph(node, state_pub))
    if readers < need:
        blockers.append(f"{state_pub.topic_name} matched with {readers} of {need} readers")
    writers, need = cmd_sub.get_publisher_count(), max(1, writers_in_graph(node, cmd_sub))
    if writers < need:
        blockers.append(f"{cmd_sub.topic_name} matched with {writers} of {need} writers")
    return blockers


def every_role_filled(node, state_pub, cmd_sub, agent_name: str = c.NodeRole.AGENT.value) -> bool:
    """The game's start condition: nothing blocks it (start_blockers)."""
    return not start_blockers(node, state_pub, cmd_sub, agent_name)


def wait_until_matched(node, publishers_and_readers, wait_s: float = MATCH_WAIT_S) -> bool:
    """Block (once, before a node's first publication) until each (publisher, n) is linked (linked_writer: n own
    readers, and every reader in the graph), or wait_s passed. Matching runs in DDS's own threads, so no spinning
    is needed. Returns whether all were matched."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        if all(linked_writer(node, pub, n) for pub, n in publishers_and_readers):
            return True
        time.sleep(0.005)
    return False
