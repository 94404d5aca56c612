"""The session's graph as a ROS 2 launch file: the nodes `rig run` starts, with the same parameters.

    ros2 launch dishbrain_rig rig.launch.py [params_file:=FILE] [out_dir:=DIR] [mode:=lockstep|realtime]
                                            [lockstep_timeout_s:=S]

params_file (default: the package's config/rig.yaml) gives every node the session's configuration; each node
gets what only its role needs beside it, as the orchestrator gives it (rig/orchestrator.py, node_parameters).
With agent cl the agent's place is the CL bridge's; with agent external it is left to the node you start.

What this graph lacks that `rig run` has (docs/ros2.md): no session key (the nodes sign nothing and accept any
message: the log is unauthenticated), no status pipes (no verdict, no liveness watch, no check of each node's
configuration digest), and no leased domain or loopback-only DDS profile (your ROS environment's own). The
session ends when the recorder, told to stop after the game's end (LAUNCH_ONLY), has closed its log. tests/test_ros_package.py
checks this file against the orchestrator.
"""
import os
import time

PACKAGE = "dishbrain_rig"
MODES = ("lockstep", "realtime")


# What the launched graph's nodes get that the orchestrator's do not: with no orchestrator to see the recorder
# catch up with the game's end, the recorder stops itself once the graph is quiet after the end, and the launch
# shuts down when it has (the other nodes get SIGINT, as the orchestrator sends them).
LAUNCH_ONLY = {"recorder": {"stop_on_end": True}}


def graph(agent, out_dir, mode, lockstep_timeout_s):
    """The session's nodes in the orchestrator's start order: (executable, node name, the parameters of the
    node's role beside the session's, LAUNCH_ONLY's included)."""
    nodes = [("recorder_node", "recorder", {"path": os.path.join(out_dir, "session.mcap"), "record_config": True,
                                            **LAUNCH_ONLY["recorder"]}),
             ("stim_encoder_node", "stim_encoder", {})]
    if agent == "cl":
        nodes.append(("cl_bridge_node", "cl_bridge", {"mode": mode, "record_dir": out_dir}))
    elif agent != "external":
        nodes.append(("agent_node", "agent", {}))
    nodes.append(("pong_game_node", "pong_game", {"mode": mode, "lockstep_timeout_s": float(lockstep_timeout_s),
                                                  "episodes_csv": os.path.join(out_dir, "game_episodes.csv")}))
    return nodes


def default_out_dir(agent, seed):
    """As `rig run`: runs/<time>-<agent>-s<seed>."""
    return os.path.join("runs", f"{time.strftime('%Y%m%d-%H%M%S')}-{agent}-s{seed}")


def session_of(params_file):
    """(agent, seed) from the file's /** section (the rest is the nodes' to read)."""
    import yaml

    with open(params_file) as f:
        section = (yaml.safe_load(f) or {}).get("/**", {}).get("ros__parameters", {})
    return str(section.get("agent", "random")), int(section.get("seed", 0))


def _nodes(context):
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def arg(name):
        return LaunchConfiguration(name).perform(context)

    params_file, mode = arg("params_file"), arg("mode")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    agent, seed = session_of(params_file)
    out_dir = arg("out_dir") or default_out_dir(agent, seed)
    os.makedirs(out_dir, exist_ok=True)
    nodes = [Node(package=PACKAGE, executable=executable, name=name, output="screen",
                  parameters=[params_file, own])
             for executable, name, own in graph(agent, out_dir, mode, arg("lockstep_timeout_s"))]
    recorder = nodes[0]
    end = OnProcessExit(target_action=recorder,
                        on_exit=[EmitEvent(event=Shutdown(reason="the recorder has closed the session's log"))])
    return nodes + [RegisterEventHandler(end)]


def generate_launch_description():
    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    config = os.path.join(get_package_share_directory(PACKAGE), "config", "rig.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=config,
                              description="the session's configuration (a ROS 2 parameters file, /** section)"),
        DeclareLaunchArgument("out_dir", default_value="",
                              description="the session folder (default runs/<time>-<agent>-s<seed>)"),
        DeclareLaunchArgument("mode", default_value="lockstep", choices=list(MODES),
                              description="lockstep (the game waits for each command) or realtime"),
        DeclareLaunchArgument("lockstep_timeout_s", default_value="10.0",
                              description="lockstep: wall seconds to wait for a command before the paddle stays"),
        OpaqueFunction(function=_nodes),
    ])
