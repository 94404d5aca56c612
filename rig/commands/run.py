"""Start the game, encoder, agent and recorder as separate ROS 2 processes on loopback-only DDS with a fresh
ROS_DOMAIN_ID, play one session, and write session.mcap, episodes.csv, metrics.json, rally_length.png and
agent_diagnostics.png (docs/rig.md). --in-process runs the same cores in this process, without ROS.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from rig.argtypes import non_negative_int, positive_float, tcp_port
from rig.commands import options

SUMMARY = "play one session through the ROS 2 graph (or in-process)"
SYNOPSIS = (f"[--episodes N | --minutes M] [--seed S] [--agent {'|'.join(options.agent_choices())}]\n"
            "[--horizon T] [--memory T] [--agent-param KEY=VALUE ...] [--condition C]\n"
            "[--profile authors] [--switch NAME=VALUE ...] [--params-file FILE] [--out DIR] [--realtime]\n"
            "[--in-process] [--foxglove [PORT]]")

# the pace of --realtime: the rig's tick (rig_interfaces.config.DEFAULT_TICK_S, in ms for the help)
REALTIME_HELP = ("tick on the wall clock at the rig's pace ({tick_ms:g} ms/tick) instead of LOCKSTEP; late commands "
                 "count as stay")
DEFAULT_LIVE_VIEW_PORT = 8765  # Foxglove's own default (recorder.live_view.DEFAULT_PORT)
LIVE_VIEW_HOST = "127.0.0.1"
SAFETY_LIMITS = (("--max-amplitude-mv", "max_amplitude_mv", "mV", "amplitude"),
                 ("--max-rate-hz", "max_rate_hz", "Hz", "pulse rate"),
                 ("--max-pulse-width-us", "max_pulse_width_us", "us", "pulse width per phase"))


def add_arguments(parser) -> None:
    from pong_game_node.game import DEFAULT_MISS_WAIT_S
    from rig.liveness import STALL_TIMEOUT_S
    from rig_interfaces.config import DEFAULT_TICK_S
    from stim_encoder.encoding import RIG_MAXIMA

    options.add_length_arguments(parser, episodes_default="70")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="session seed; every random stream derives from it (default 0)")
    options.add_agent_arguments(parser)
    options.add_startup_timeout_argument(parser)
    options.add_condition_argument(parser)
    for flag, limit, unit, what in SAFETY_LIMITS:
        top = getattr(RIG_MAXIMA, limit)
        parser.add_argument(flag, type=positive_float, default=top, metavar=unit.upper(),
                            help=f"safety envelope: refuse any frame above this {what} (default and maximum: the "
                                 f"rig's {top:g} {unit}; it can be lowered, never raised)")
    options.add_profile_arguments(parser)
    parser.add_argument("--out", type=Path, default=None,
                        help="session folder (default runs/<time>-<agent>-s<seed>)")
    parser.add_argument("--realtime", action="store_true", help=REALTIME_HELP.format(tick_ms=DEFAULT_TICK_S * 1000))
    parser.add_argument("--scheduling", choices=("realtime", "normal"), default="realtime",
                        help="REALTIME only: 'realtime' (default) runs the game, encoder and agent under SCHED_FIFO "
                             "where the system permits it (a one-line note in the logs and metrics.json where not) "
                             "and the recorder at nice 19; 'normal' leaves every node at the default scheduling")
    parser.add_argument("--lockstep-timeout", type=positive_float, default=10.0, metavar="S",
                        help="LOCKSTEP: wall seconds to wait for a command before the paddle stays (default 10)")
    parser.add_argument("--stall-timeout", type=positive_float, default=None, metavar="S",
                        help=f"end the session INCOMPLETE, naming the node, when one node's work stands still for S "
                             f"wall seconds (stopped, hung, frozen; never a merely slow one). Default "
                             f"{STALL_TIMEOUT_S:g}, or twice --lockstep-timeout if that is longer; it must exceed "
                             f"--lockstep-timeout, and with --realtime the post-miss wait ({DEFAULT_MISS_WAIT_S:g} s)")
    parser.add_argument("--in-process", action="store_true",
                        help="run the same cores in this process without ROS (fast; no MCAP)")
    options.add_domain_id_argument(parser, help="ROS_DOMAIN_ID to use (default: a free one, locked for the run)")
    options.add_no_progress_argument(parser)
    parser.add_argument("--unauthenticated-bridge", action="store_true",
                        help="--agent external: accept a bridge that does not sign its messages (docs/bridge.md); "
                             "anyone on the domain can then play, so the session is UNAUTHENTICATED, never COMPLETE")
    parser.add_argument("--foxglove", type=tcp_port, nargs="?", const=DEFAULT_LIVE_VIEW_PORT, default=None,
                        metavar="PORT",
                        help=f"a live view: serve every topic on ws://127.0.0.1:PORT (default "
                             f"{DEFAULT_LIVE_VIEW_PORT}) through Foxglove's WebSocket protocol while the session plays, view-only, at most "
                             "~30 messages per topic per second; open it in Foxglove with the layout `rig run` "
                             "prints (needs the extra foxglove: pip install 'dishbrain-rig[foxglove]'; "
                             "docs/live_view.md)")
    parser.add_argument("--strict", action="store_true",
                        help="stop the session at the first foreign publisher on a rig topic (otherwise it runs on "
                             "and is reported CONTAMINATED, exit code 3)")
    parser.add_argument("--params-file", type=Path, default=None, metavar="FILE",
                        help="the session's configuration from a ROS 2 parameters file (its /** section, as "
                             "config/rig.yaml; docs/ros2.md); the configuration options given beside it win")
    remember_given(parser, CONFIGURATION_OPTIONS)


# the options that set the session's configuration: beside --params-file, those given on the command line win
CONFIGURATION_OPTIONS = ("episodes", "minutes", "seed", "agent", "external_node", "horizon", "memory", "agent_param",
                         "condition", "max_amplitude_mv", "max_rate_hz", "max_pulse_width_us", "profile", "switch")
GIVEN = "given_options"  # the namespace attribute: the dests of CONFIGURATION_OPTIONS given on the command line


def remember_given(parser, dests) -> None:
    """Each of these options records, when it is given, that it was (argparse keeps only the value, and a value
    given equal to its default must still win over the file)."""
    for action in parser._actions:
        if action.dest in dests:
            base = type(action)

            def call(self, parser, namespace, values, option_string=None, _base=base):
                setattr(namespace, GIVEN, getattr(namespace, GIVEN, frozenset()) | {self.dest})
                _base.__call__(self, parser, namespace, values, option_string)

            action.__class__ = type(f"Given{base.__name__}", (base,), {"__call__": call})


def with_params_file(args):
    """args with each configuration option not given on the command line taken from --params-file, and the
    parameters no option sets (tick, cap, stimulation code); (args, None) without the file."""
    from rig.params_file import ParamsFileError, read_params_file

    if args.params_file is None:
        return args, None
    try:
        cfg = read_params_file(args.params_file)
    except ParamsFileError as exc:
        fail(str(exc))
    given = getattr(args, GIVEN, frozenset())
    from_file = {"seed": cfg.seed, "agent": cfg.agent, "condition": cfg.condition.value,
                 "max_amplitude_mv": cfg.envelope.max_amplitude_mv, "max_rate_hz": cfg.envelope.max_rate_hz,
                 "max_pulse_width_us": cfg.envelope.max_pulse_width_us}
    if cfg.external_node:
        from_file["external_node"] = cfg.external_node
    for dest, value in from_file.items():
        if dest not in given:
            setattr(args, dest, value)
    if not {"episodes", "minutes"} & given:
        args.episodes, args.minutes = cfg.episodes, cfg.minutes
    if "profile" not in given:  # a profile given replaces the file's switches; --switch still overrides one
        args.switch = [f"{k}={v}" for k, v in cfg.switches.items()] + list(args.switch)
    return args, cfg


def fail(text: str):
    options.fail("run", text)


def session_config(args):
    """The session's configuration from the arguments; a bad combination fails in one line."""
    from rig_interfaces.config import CL_AGENT, EXTERNAL_AGENT, SessionConfig
    from stim_encoder.encoding import SafetyEnvelope

    args, from_file = with_params_file(args)
    try:
        params = options.agent_params(args)
        if from_file is not None and from_file.agent == args.agent:  # the file's agent's, under the command line's
            params = dict(from_file.agent_params, **params)
        envelope = SafetyEnvelope(args.max_amplitude_mv, args.max_rate_hz, args.max_pulse_width_us)
        external = args.agent == EXTERNAL_AGENT
        if external and args.in_process:
            fail("--agent external plays outside the rig: it needs the graph; drop --in-process")
        if args.unauthenticated_bridge and not external:
            fail("--unauthenticated-bridge is for --agent external (the rig's own agents always sign)")
        cfg = SessionConfig(seed=args.seed, agent=args.agent, agent_params=params, condition=args.condition,
                            episodes=args.episodes if args.episodes or args.minutes else 70,
                            minutes=args.minutes, envelope=envelope,
                            external_node=args.external_node if external else "",
                            switches=options.profile_switches(args))
        if from_file is not None:  # what only the file sets
            cfg = dataclasses.replace(cfg, tick_s=from_file.tick_s, cap_minutes=from_file.cap_minutes,
                                      stimulation=from_file.stimulation)
        if args.agent == CL_AGENT and args.in_process and cfg.agent_params.get("source") != "culture":
            fail("--agent cl --in-process plays only on the culture (--agent-param source=culture); the noise "
                 "source is cl-sdk's and needs the graph (drop --in-process)")
        return cfg
    except ValueError as exc:
        fail(str(exc))


def stall_timeout_s(args):
    """--stall-timeout, checked against what a session that plays on still does: a game waiting out its lockstep
    timeouts plays a tick per timeout, and REALTIME's post-miss wait asks no command of the agent."""
    from pong_game_node.game import DEFAULT_MISS_WAIT_S

    bound = args.stall_timeout
    if bound is None:
        return None
    if args.in_process:
        fail("--stall-timeout watches the graph's node processes: drop --in-process")
    if not bound > args.lockstep_timeout:
        fail(f"--stall-timeout {bound:g} must exceed --lockstep-timeout ({args.lockstep_timeout:g} s): a game "
             f"waiting out its timeouts is still playing")
    if args.realtime and not bound > DEFAULT_MISS_WAIT_S:
        fail(f"--stall-timeout {bound:g} must exceed the post-miss wait with --realtime ({DEFAULT_MISS_WAIT_S:g} s "
             f"without a command)")
    return bound


def live_view_port(args):
    """--foxglove's port, checked before any node starts: the extra is installed and the port free on loopback."""
    import socket
    from importlib.util import find_spec

    if args.foxglove is None:
        return None
    if args.in_process:
        fail("--foxglove serves the graph's topics: drop --in-process")
    if find_spec("foxglove") is None:
        fail("--foxglove needs foxglove-sdk: pip install 'dishbrain-rig[foxglove]'")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((LIVE_VIEW_HOST, args.foxglove))
        except OSError as exc:
            fail(f"--foxglove {args.foxglove}: {LIVE_VIEW_HOST}:{args.foxglove} is not free ({exc.strerror})")
    return args.foxglove


def live_view_text(port: int) -> str:
    from importlib import resources

    layout = resources.files("recorder") / "foxglove_layout.json"
    return (f"live view: ws://{LIVE_VIEW_HOST}:{port} from the game's start (Foxglove: Open connection > Foxglove "
            f"WebSocket; layout: {layout})")


def writable_folder(args) -> Path:
    """--out (or the default runs/<time>-<agent>-s<seed>), refused before any node starts if it is unwritable."""
    out = args.out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{args.agent}-s{args.seed}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write-test").write_text("")
        (out / ".write-test").unlink()
    except OSError as exc:
        fail(f"cannot write to --out {out}: {exc.strerror}")
    return out


def run(args) -> int:
    from rig.session import exit_code, run_graph_session, run_inprocess_session, summary_text
    from rig_interfaces.config import CL_AGENT
    from rig_interfaces.dds import DomainBusy

    cfg = session_config(args)
    if args.agent == CL_AGENT:  # before any node starts: a layout and limits the bridge takes, a Python with cl-sdk
        from rig.cl_python import ClUnavailable, cl_python
        from rig_interfaces.config import bridge_setup

        try:
            bridge_setup(cfg)
        except ValueError as exc:
            fail(str(exc))
        try:
            if not args.in_process:  # in-process, the culture plays without cl-sdk (rig/culture_player.py)
                cl_python()
        except ClUnavailable as exc:
            fail(str(exc))
    if not args.in_process:
        from rig_interfaces.executor_choice import executor_name

        try:
            executor_name()  # RIG_EXECUTOR: every node would refuse to start with another value
        except ValueError as exc:
            fail(str(exc))
    stall = stall_timeout_s(args)
    port = live_view_port(args)
    out = writable_folder(args)
    if args.in_process and args.realtime:
        fail("--realtime needs the graph; drop --in-process")
    if port is not None:
        print(live_view_text(port), flush=True)
    try:
        if args.in_process:
            report = run_inprocess_session(cfg, out)
        else:
            report = run_graph_session(cfg, out, mode="realtime" if args.realtime else "lockstep",
                                       progress=False if args.no_progress else None, domain_id=args.domain_id,
                                       lockstep_timeout_s=args.lockstep_timeout, strict=args.strict,
                                       scheduling=args.scheduling, startup_timeout_s=options.startup_timeout_s(args),
                                       unauthenticated_bridge=args.unauthenticated_bridge, live_view_port=port,
                                       stall_timeout_s=stall)
    except DomainBusy as exc:
        fail(str(exc))
    except OSError as exc:  # e.g. the disk filled up: every node has been stopped by then
        written = ", ".join(f"{p.name} ({p.stat().st_size} B)" for p in sorted(out.iterdir()) if p.is_file())
        fail(f"cannot write the session's outputs in {out}: {exc.strerror or exc}; written: {written or 'nothing'}")
    print(summary_text(report, out))
    return exit_code(report)
