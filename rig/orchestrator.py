"""Runs one session through the real ROS 2 graph: each node its own process, loopback-only DDS, own domain.

Every node gets the whole session configuration as typed ROS parameters and a pipe back to the orchestrator
(rig_interfaces.status): it reports `ready` with the digest of the configuration it rebuilt (a node whose digest
differs stops the session), and the game reports `started`, `progress` and `over`, so nothing here depends on
the wording of a log line. Start order: recorder, encoder, agent, then the game, which waits until every
role is filled. On completion the game stops, the recorder is given until its `recorded` status has caught up
with the game's last tick and gone quiet, then the agent, the encoder and the recorder are stopped with SIGINT
(nothing sent on a topic can stop a node). A node that dies before the game is done marks the session incomplete: the others are
stopped with SIGINT (the recorder then closes its file properly) and the report says who died and how.
A node that is alive but makes no progress (its heartbeat's work count stands still for stall_timeout_s: stopped,
hung, deactivated) ends the session INCOMPLETE the same way, named (rig.liveness).
Ctrl-C does the same with the reason 'interrupted'. Children run in their own process group, so a terminal's
Ctrl-C reaches only the orchestrator, which then shuts them down in order.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional

from rig_interfaces import contract as c
from rig_interfaces import scheduling as sched
from rig_interfaces.config import CL_AGENT, EXTERNAL_AGENT, SessionConfig, to_parameters
from rig_interfaces.dds import (PROFILE, lease_domain, loopback_env, participants_on_domain, remove_dead_segments,
                                shared_memory_segments)
from rig_interfaces.status import PARENT_ENV, Status, StatusError, parse_status
from rig_interfaces.executor_choice import executor_name
from rig_interfaces.trust import KEYS_ENV, SessionKey
from rig.liveness import STALL_TIMEOUT_S, ProgressWatch, process_stopped
from rig.progress import ProgressBar

NODES = (c.NodeRole.RECORDER, c.NodeRole.ENCODER, c.NodeRole.AGENT, c.NodeRole.GAME)  # start order
MODULES = {c.NodeRole.RECORDER: "recorder.node", c.NodeRole.ENCODER: "stim_encoder.node",
           c.NodeRole.AGENT: "agent_node.node", c.NodeRole.GAME: "pong_game_node.node"}
CL_BRIDGE_MODULE = "cl_bridge.node"  # fills the agent role with --agent cl, in its own interpreter (rig.cl_python)
# `rig run --foxglove`: the live view (recorder/live_view.py), no role of the session: started with the nodes at
# nice 19, let subscribe (SIGUSR1) once every node has published, stopped first; its death is reported but ends
# nothing (docs/live_view.md)
LIVE_VIEW_MODULE, LIVE_VIEW_NAME = "recorder.live_view", "live_view"
LIVE_VIEW_SCHEDULING = f"nice:{sched.RECORDER_NICE}"
LIVE_VIEW_JOIN = signal.SIGUSR1  # recorder.live_view.JOIN_SIGNAL (the orchestrator imports no rclpy node)
# an outside agent reports no heartbeat: it has held its first answer at most this long after the game started
EXTERNAL_LINK_WAIT_S = 6.0  # rig_interfaces.matching.MATCH_WAIT_S (5 s) and a margin


@dataclass
class GraphResult:
    out_dir: Path
    complete: bool
    reason: str
    exit_codes: Dict[str, Optional[int]]
    wall_s: float
    domain_id: int
    logs: Dict[str, Path] = field(default_factory=dict)
    bad_status_lines: int = 0
    foreign: List[str] = field(default_factory=list)  # "publisher on topic", as the recorder saw them
    bad_input: Dict[str, Dict[str, int]] = field(default_factory=dict)  # node -> reason -> refused inputs
    scheduling: Dict[str, dict] = field(default_factory=dict)  # node -> requested policy, what its threads got
    authenticated: bool = True  # False: an outside bridge ran unsigned (--unauthenticated-bridge); never COMPLETE
    devices: Dict[str, dict] = field(default_factory=dict)  # node -> its device (the CL bridge: backend, attributes)

    @property
    def contaminated(self) -> bool:
        """Anyone but the session's own nodes published on a rig topic, or a node had to refuse input that
        no node of the session sends (the encoder refusing its own frames under a lowered envelope is not)."""
        own = {(c.NodeRole.ENCODER.value, "refused_frames")}
        return bool(self.foreign) or any(n for node, reasons in self.bad_input.items()
                                         for reason, n in reasons.items()
                                         if (node, reason) not in own and not _own_pulse_refusal(node, reason))


def _own_pulse_refusal(node: str, reason: str) -> bool:
    """The CL bridge refusing a pulse of the rig's own frames over the CL limits (a gain set too high):
    reported, but no one attacked the session."""
    return node == c.NodeRole.AGENT.value and reason.startswith("refused_pulses:")


def node_command(role: c.NodeRole, cfg: SessionConfig, params: dict) -> List[str]:
    """The command that starts a role's node; with --agent cl the agent role is the CL bridge, run by the
    interpreter that has cl-sdk (which may not be this one)."""
    if role == c.NodeRole.AGENT and cfg.agent == CL_AGENT:
        from rig.cl_python import cl_python

        return [cl_python(), "-m", CL_BRIDGE_MODULE] + ros_args(params)
    return [sys.executable, "-m", MODULES[role]] + ros_args(params)


def node_parameters(cfg: SessionConfig, out_dir: Path, mode: str, lockstep_timeout_s: float) -> Dict[str, dict]:
    """Every node gets the whole session configuration as typed parameters, plus what only its role needs."""
    session = to_parameters(cfg)
    extra = {
        c.NodeRole.RECORDER: {"path": str(out_dir / "session.mcap"), "record_config": True},
        c.NodeRole.ENCODER: {},
        # the CL bridge: its timing, and the session folder for the device's own recording (cl_bridge.neural_record)
        c.NodeRole.AGENT: {"mode": mode, "record_dir": str(out_dir)} if cfg.agent == CL_AGENT else {},
        c.NodeRole.GAME: {"mode": mode, "lockstep_timeout_s": float(lockstep_timeout_s),
                          "episodes_csv": str(out_dir / "game_episodes.csv")},
    }
    return {role: dict(session, **extra[role]) for role in roles_to_start(cfg)}


def roles_to_start(cfg: SessionConfig):
    """Every role, in start order; with an external agent, all but the agent (the outside node plays)."""
    return tuple(r for r in NODES if not (r == c.NodeRole.AGENT and cfg.agent == EXTERNAL_AGENT))


def last_start_wait(game_log: Path) -> str:
    """What the game last said it waits for before it starts (pong_game_node: "waiting to start: ..."), or ""."""
    try:
        with open(game_log, "rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - 8192))
            tail = f.read().decode(errors="replace")
    except OSError:
        return ""
    said = [line.split("waiting to start: ", 1)[1] for line in tail.splitlines() if "waiting to start: " in line]
    return f"the game waits for: {said[-1].strip()}" if said else ""


def external_agent_instructions(cfg: SessionConfig, env: Dict[str, str]) -> str:
    """What an outside agent needs to join this session's graph: its node name and its environment."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "RMW_IMPLEMENTATION",
            "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "RMW_FASTRTPS_USE_QOS_FROM_XML")
    keys += (KEYS_ENV,) if KEYS_ENV in env else ()  # the key file's path (mode 0600 in a 0700 directory)
    return (f"external agent: start node '{cfg.external_node}' (it takes /stim/frame and sends /paddle/cmd; "
            f"docs/bridge.md) with this environment:\n  env " + " ".join(f"{k}={env[k]}" for k in keys))


def ros_args(params: dict) -> List[str]:
    """`--ros-args -p name:=value` with each value written so that ROS parses it back to the same type:
    strings always quoted (so '4' stays a string), floats always with a decimal point or exponent."""
    args = ["--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            text = str(v).lower()
        elif isinstance(v, int):
            text = str(v)
        elif isinstance(v, float):
            text = repr(v)
        else:
            text = json.dumps(str(v))
        args += ["-p", f"{k}:={text}"]
    return args


class _Child:
    """One node process: its output goes to a log file, its status pipe is read into `statuses`."""

    def __init__(self, role: c.NodeRole, cmd: List[str], env: Dict[str, str], log_path: Path,
                 on_status=None, keep_fds=()) -> None:
        self.name, self.log_path = getattr(role, "value", role), log_path  # a role, or the name of a helper
        self.log = open(log_path, "w")
        read_fd, write_fd = os.pipe()
        cmd = cmd + ["-p", f"status_fd:={write_fd}"]
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     pass_fds=(write_fd, *keep_fds))
        os.close(write_fd)
        self._latest: Dict[Status, object] = {}  # the latest report of each kind (memory stays flat)
        self.bad_lines = 0
        self.thread = threading.Thread(target=self._read_status, args=(read_fd, on_status), daemon=True)
        self.thread.start()

    def _read_status(self, fd: int, on_status) -> None:
        with os.fdopen(fd, "rb") as pipe:
            for line in pipe:
                try:
                    report = parse_status(line)
                except StatusError:
                    self.bad_lines += 1
                    continue
                self._latest[report.status] = report
                if on_status:
                    on_status(self, report)

    def has(self, status: Status) -> bool:
        return self.latest(status) is not None

    def latest(self, status: Status):
        return self._latest.get(status)

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float) -> Optional[int]:
        """SIGINT (and SIGCONT, so that a stopped node gets it), then SIGKILL if it does not exit in time.
        Returns the exit code."""
        self.signal(signal.SIGINT)
        self.signal(signal.SIGCONT)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.proc.wait(5)
        self.thread.join(2)
        self.log.close()
        return self.proc.returncode


class Terminated(Exception):
    """SIGTERM or SIGHUP reached the orchestrator: shut the session down as for Ctrl-C."""


def _on_terminate(signum, frame):
    raise Terminated(signal.Signals(signum).name)


SCHEDULINGS = ("realtime", "normal")


def scheduling_requests(mode: str, scheduling: str, agent: str = "") -> Dict[str, str]:
    """RIG_SCHEDULING per node (rig_interfaces.scheduling): in REALTIME with scheduling 'realtime' (the default),
    SCHED_FIFO for the loop (game, encoder, agent) and nice 19 for the recorder; nothing otherwise (LOCKSTEP runs
    flat out, and a flat-out SCHED_FIFO loop would only starve the rest of the machine). The CL bridge keeps
    normal scheduling: cl-sdk starts its own processes and threads (the simulator), which would inherit the
    policy and whose busy-waits nobody here has measured under SCHED_FIFO."""
    if scheduling not in SCHEDULINGS:
        raise ValueError(f"scheduling must be one of {', '.join(SCHEDULINGS)}, got {scheduling!r}")
    if mode != "realtime" or scheduling != "realtime":
        return {}
    loop = f"fifo:{sched.LOOP_PRIORITY}"
    requests = {c.NodeRole.GAME.value: loop, c.NodeRole.ENCODER.value: loop, c.NodeRole.AGENT.value: loop,
                c.NodeRole.RECORDER.value: f"nice:{sched.RECORDER_NICE}"}
    if agent == CL_AGENT:
        del requests[c.NodeRole.AGENT.value]
    return requests


def run_graph(cfg: SessionConfig, out_dir: Path, mode: str = "lockstep", domain_id: Optional[int] = None,
              progress: Optional[bool] = None, lockstep_timeout_s: float = 10.0, startup_timeout_s: float = 30.0,
              dds_profile: Path = PROFILE, on_started=None, on_progress=None, strict: bool = False,
              scheduling: str = "realtime", stall_timeout_s: Optional[float] = None,
              unauthenticated_bridge: bool = False, live_view_port: Optional[int] = None) -> GraphResult:
    """Play one session through the graph and return how it ended. Outputs land in out_dir.

    on_started(pids by node name) is called once all processes are started; on_progress(rallies done) after
    each completed rally (from a status-reading thread). strict: stop at the first foreign publisher.
    scheduling: 'realtime' (default; REALTIME mode only, see scheduling_requests) or 'normal'.
    stall_timeout_s: a node whose work count does not move for this long ends the session INCOMPLETE
    (rig.liveness); None: STALL_TIMEOUT_S, or twice the lockstep timeout if that is longer.
    unauthenticated_bridge: with --agent external, accept the bridge's unsigned messages (the session is then
    never COMPLETE; rig_interfaces.trust).
    live_view_port: serve every topic on ws://127.0.0.1:<port> for Foxglove while the game plays (the live view)."""
    executor_name()  # a RIG_EXECUTOR no node could spin with: one line, before any process starts
    if stall_timeout_s is None:
        stall_timeout_s = max(STALL_TIMEOUT_S, 2 * lockstep_timeout_s)
    if not stall_timeout_s > lockstep_timeout_s:
        raise ValueError(f"stall_timeout_s ({stall_timeout_s:g} s) must exceed lockstep_timeout_s "
                         f"({lockstep_timeout_s:g} s): a game waiting out its timeouts still plays")
    session = GraphSession(cfg, out_dir, mode, node_parameters(cfg, out_dir, mode, lockstep_timeout_s),
                           scheduling_requests(mode, scheduling, cfg.agent), startup_timeout_s, stall_timeout_s,
                           strict, Callbacks(progress, on_started, on_progress))
    session.live_view_port = live_view_port
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _on_terminate) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        key = SessionKey(unsigned_ok=(c.NodeRole.AGENT.value,) if unauthenticated_bridge else ())
        try:
            with lease_domain(domain_id) as lease:
                session.run(lease, key, dds_profile)
        finally:
            key.close()
        result = session.result()
        result.authenticated = not unauthenticated_bridge
        return result
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@dataclass
class Callbacks:
    """What the caller watches: the progress bar (None: on a terminal), on_started(pids), on_progress(rallies)."""

    progress: Optional[bool] = None
    on_started: Optional[Callable[[Dict[str, int]], None]] = None
    on_progress: Optional[Callable[[int], None]] = None


class GraphSession:
    """One session's graph: its node processes on a leased domain, the statuses they report, and how it ended.

    run() = start() the nodes, watch() until the session ends, shut_down() in order; result() says how."""

    def __init__(self, cfg: SessionConfig, out_dir: Path, mode: str, params: Dict[c.NodeRole, dict],
                 requests: Dict[str, str], startup_timeout_s: float, stall_timeout_s: float, strict: bool,
                 callbacks: Callbacks) -> None:
        self.cfg, self.out_dir, self.mode = cfg, out_dir, mode
        self.params, self.requests, self.strict, self.callbacks = params, requests, strict, callbacks
        self.startup_timeout_s = startup_timeout_s
        self.digest = cfg.digest()
        self.children: Dict[str, _Child] = {}
        self.mismatched: List[str] = []
        self.foreign: List[str] = []
        self.stopped: List[str] = []  # emergency stops of stimulation a node obeyed: "node (request)"
        self.faults: List[str] = []  # nodes that cannot play (a refused start, a device fault): "node: fault"
        self.devices: Dict[str, dict] = {}  # node -> the device it opened (backend, system attributes)
        self.scheduling_seen: Dict[str, dict] = {}
        self.liveness = ProgressWatch([r.value for r in roles_to_start(cfg)], stall_timeout_s)
        self.reason, self.complete = "", False
        self.codes: Dict[str, Optional[int]] = {}
        self.domain_id = -1
        self.started_at = time.monotonic()
        self.total = cfg.episodes if cfg.episodes else cfg.minutes * 60 / cfg.tick_s
        self.bar: Optional[ProgressBar] = None
        self.live_view_port: Optional[int] = None
        self.live_view: Optional[_Child] = None
        self.live_view_joined = False
        self.game_started_at: Optional[float] = None

    def run(self, lease, key: SessionKey, dds_profile: Path = PROFILE) -> None:
        segments_before = shared_memory_segments()
        try:
            self.start(lease, key, dds_profile)
            self.watch()
        except KeyboardInterrupt:
            self.reason = "interrupted (Ctrl-C)"
        except Terminated as exc:
            self.reason = f"interrupted ({exc})"
        finally:
            self.shut_down(segments_before)

    def start(self, lease, key: SessionKey, dds_profile: Path = PROFILE) -> None:
        """Every node in start order, each with its log, its status pipe and the domain lease kept open."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / "logs").mkdir(exist_ok=True)
        self.domain_id = lease.domain_id
        env = dict(loopback_env(lease.domain_id, profile=dds_profile), **{PARENT_ENV: str(os.getpid())})
        self.bar = ProgressBar(self.total, label=f"{self.cfg.agent} seed {self.cfg.seed}",
                               unit="rallies" if self.cfg.episodes else "ticks", enabled=self.callbacks.progress)
        for role in roles_to_start(self.cfg):
            cmd = node_command(role, self.cfg, self.params[role])
            child_env = dict(env, **{sched.ENV: self.requests[role.value]}) if role.value in self.requests else env
            key_args, key_fd = key.child_args()  # the session key, on an inherited pipe (never in argv)
            self.children[role.value] = _Child(role, cmd + key_args, child_env,
                                               self.out_dir / "logs" / f"{role.value}.log", self.on_status,
                                               keep_fds=(lease.fileno(), key_fd))
            os.close(key_fd)
        self.start_live_view(env)
        if self.cfg.agent == EXTERNAL_AGENT:
            print(external_agent_instructions(self.cfg, dict(env, **{KEYS_ENV: key.bridge_key_file()})), flush=True)
        if self.callbacks.on_started:
            self.callbacks.on_started({n: ch.proc.pid for n, ch in self.children.items()})

    def on_status(self, child: _Child, report) -> None:
        """From each child's status-reading thread."""
        if report.status == Status.READY and report.config != self.digest:
            self.mismatched.append(child.name)
        elif report.status == Status.STOPPED:
            self.stopped.append(f"{report.node} ({report.request})")
        elif report.status == Status.FAULT:
            self.faults.append(f"{report.node}: {report.fault}")
        elif report.status == Status.DEVICE:
            self.devices[child.name] = dict(report.device)
        elif report.status == Status.FOREIGN:
            self.foreign.append(f"{report.foreign[0]} on {report.foreign[1]}")
        elif report.status == Status.HEARTBEAT:
            self.liveness.observe(child.name, report.counters["count"], time.monotonic())
        elif report.status in (Status.PROGRESS, Status.OVER):
            # rallies or ticks done; the tick count moves the line on every tick in REALTIME
            done = report.counters["episodes"] if self.cfg.episodes else report.counters["tick"]
            self.bar.update(self.total if report.status == Status.OVER else done,
                            extra=f"tick {report.counters['tick']}" if self.cfg.episodes else "")
            if self.callbacks.on_progress and report.status == Status.PROGRESS:
                self.callbacks.on_progress(report.counters["episodes"])

    def watch(self) -> None:
        """Until the game is over or something ends the session early; sets complete and reason."""
        game = self.children[c.NodeRole.GAME.value]
        while True:
            if game.has(Status.STARTED) and not self.liveness.started:
                self.liveness.start(time.monotonic())
                self.game_started_at = time.monotonic()
                if self.requests:  # read back once the graph is connected (every DDS thread exists by then)
                    self.scheduling_seen.update(_scheduling_report(self.children, self.requests))
            self.let_live_view_join()
            reason = self.ending(game)
            if reason is not None:
                self.reason = reason
                return
            time.sleep(0.05)

    def start_live_view(self, env: Dict[str, str]) -> None:
        """The live view's process, if asked for: it serves at once and subscribes when let (let_live_view_join)."""
        if self.live_view_port is None:
            return
        cmd = [sys.executable, "-m", LIVE_VIEW_MODULE] + ros_args({"port": int(self.live_view_port)})
        self.live_view = _Child(LIVE_VIEW_NAME, cmd, dict(env, **{sched.ENV: LIVE_VIEW_SCHEDULING}),
                                self.out_dir / "logs" / f"{LIVE_VIEW_NAME}.log")

    def every_node_has_published(self) -> bool:
        """The encoder and the agent have each sent their first message (their heartbeat's work count is above 0):
        each held it until its own readers were matched, so a subscriber joining now is counted in no one's
        place. An outside agent sends no heartbeat: EXTERNAL_LINK_WAIT_S after the game's start instead."""
        if self.game_started_at is None:
            return False
        for role in (c.NodeRole.ENCODER, c.NodeRole.AGENT):
            child = self.children.get(role.value)
            beat = child.latest(Status.HEARTBEAT) if child is not None else None
            if child is not None and (beat is None or beat.counters["count"] < 1):
                return False
        return (self.cfg.agent != EXTERNAL_AGENT
                or time.monotonic() - self.game_started_at >= EXTERNAL_LINK_WAIT_S)

    def let_live_view_join(self) -> None:
        if (self.live_view is not None and not self.live_view_joined and self.live_view.has(Status.READY)
                and self.every_node_has_published()):
            self.live_view.signal(LIVE_VIEW_JOIN)
            self.live_view_joined = True

    def stop_live_view(self) -> None:
        if self.live_view is None:
            return
        died = self.live_view.proc.poll()
        code = self.live_view.stop(10)
        if died is not None and died != 0:
            print(f"rig run: warning: the live view stopped during the session (exit code {died}; see "
                  f"{self.live_view.log_path}); the session played on", file=sys.stderr, flush=True)
        elif code not in (0, None):
            print(f"rig run: warning: the live view exited with code {code} (see {self.live_view.log_path})",
                  file=sys.stderr, flush=True)

    def ending(self, game: _Child) -> Optional[str]:
        """Why the session ends now (and whether it completed: self.complete), or None while it plays on."""
        over = game.has(Status.OVER)
        dead = [n for n, ch in self.children.items() if n != game.name and ch.proc.poll() is not None]
        if self.mismatched:
            return (f"{', '.join(self.mismatched)} rebuilt a different session configuration from its "
                    f"parameters (see {self.out_dir / 'logs'})")
        if self.faults:  # before a death: a node ends its process after it reported its fault
            return self.faults[0]  # "cl_bridge: device fault ...: stimulation interrupted"
        if self.stopped:
            return f"emergency stop of stimulation obeyed by {self.stopped[0]}"
        if self.strict and self.foreign:
            return f"--strict: a foreign publisher joined the session ({self.foreign[0]})"
        if game.proc.poll() is not None:
            if game.proc.returncode == 0 and over:
                self.complete = True
                return "completed"
            return f"pong_game exited with code {game.proc.returncode} (see {game.log_path})"
        if dead:
            for n in dead:  # a node that said why it stopped (fault) before it exited: its last lines first
                self.children[n].thread.join(2)
            if self.faults:
                return self.faults[0]
            return "; ".join(f"{n} died with exit code {self.children[n].proc.returncode} "
                             f"(see {self.children[n].log_path})" for n in dead)
        if not game.has(Status.STARTED) and time.monotonic() - self.started_at > self.startup_timeout_s:
            crowd = participants_on_domain(self.domain_id)
            why = last_start_wait(game.log_path)
            return (f"the graph did not connect within {self.startup_timeout_s:g} s ({why + '; ' if why else ''}"
                    f"see {self.out_dir / 'logs'}; {crowd} DDS participants on domain {self.domain_id})")
        if not over:
            stall = self.liveness.stalled(time.monotonic(),
                                          lambda n: process_stopped(self.children[n].proc.pid))
            if stall is not None:
                return f"{stall.describe()} (stall timeout {self.liveness.stall_timeout_s:g} s)"
        return None

    def shut_down(self, segments_before=frozenset()) -> None:
        """The nodes in order (_shut_down), then whatever they left running and their shared memory."""
        if threading.current_thread() is threading.main_thread():  # a second signal must not cut the shutdown
            for sig in (signal.SIGTERM, signal.SIGHUP):
                signal.signal(sig, signal.SIG_IGN)
        self.stop_live_view()  # first: a viewer holds nothing the session needs
        self.codes = _shut_down(self.children, self.complete)
        _end_leftovers()
        remove_dead_segments(shared_memory_segments() - segments_before)
        if self.bar is not None:
            self.bar.close()

    def result(self) -> GraphResult:
        done = {n: ch.latest(Status.DONE) for n, ch in self.children.items()}
        return GraphResult(self.out_dir, self.complete, self.reason, self.codes, time.monotonic() - self.started_at,
                           self.domain_id, {n: ch.log_path for n, ch in self.children.items()},
                           sum(ch.bad_lines for ch in self.children.values()), sorted(set(self.foreign)),
                           {n: dict(r.bad_input) for n, r in done.items() if r is not None and r.bad_input},
                           self.scheduling_seen, devices=dict(self.devices))


def _scheduling_report(children: Dict[str, _Child], requests: Dict[str, str]) -> Dict[str, dict]:
    """node -> what was asked, how many of its threads run under each policy, its nice value, and a one-line
    note where the request was not met (e.g. SCHED_FIFO not permitted in this container)."""
    out = {}
    for name, ch in children.items():
        asked = requests.get(name)
        threads = sched.thread_policies(ch.proc.pid)
        entry = {"requested": asked, "threads": threads}
        try:
            entry["nice"] = os.getpriority(os.PRIO_PROCESS, ch.proc.pid)
        except OSError:
            pass
        if asked and asked.startswith("fifo") and threads is not None and set(threads) != {"SCHED_FIFO"}:
            entry["note"] = (f"{name}: asked for SCHED_FIFO, threads run {threads} (not permitted here?); "
                             f"see {ch.log_path}")
        out[name] = entry
    return out


def marked_processes(parent_pid: int) -> List[int]:
    """Live processes whose environment carries this orchestrator's mark (RIG_PARENT_PID): the nodes it started
    and whatever they started in turn (cl-sdk's simulator runs in a session of its own, so a SIGKILLed bridge
    leaves it behind, still running)."""
    mark = f"{PARENT_ENV}={parent_pid}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                if mark in f.read().split(b"\0"):
                    found.append(int(entry))
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return found


def _end_leftovers(grace_s: float = 3.0) -> None:
    """After the shutdown: SIGTERM, then SIGKILL, whatever this session's processes left running."""
    deadline = time.monotonic() + grace_s
    for sig in (signal.SIGTERM, signal.SIGKILL):
        pids = marked_processes(os.getpid())
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        while pids and time.monotonic() < deadline:
            time.sleep(0.1)
            pids = marked_processes(os.getpid())
        if not pids:
            return


def _shut_down(children: Dict[str, _Child], complete: bool) -> Dict[str, Optional[int]]:
    """Game first; after a completed session, let the recorder catch up; then agent, encoder, recorder."""
    codes: Dict[str, Optional[int]] = {}
    game, rec = children.get(c.NodeRole.GAME.value), children.get(c.NodeRole.RECORDER.value)
    if game is not None:
        codes[game.name] = game.stop(10)
    if rec is not None and complete:
        _wait_until_recorded(rec, game.latest(Status.OVER).counters["tick"])
    for role in (c.NodeRole.AGENT, c.NodeRole.ENCODER, c.NodeRole.RECORDER):
        if role.value in children:
            codes[role.value] = children[role.value].stop(10)
    return codes


def _wait_until_recorded(rec: _Child, last_tick: int, quiet_s: float = 0.4, timeout_s: float = 15.0) -> None:
    """Until the recorder has seen the game's last tick and its message count has not moved for quiet_s (the
    `end` event and the last answers arrive just after the last state), or timeout_s."""
    deadline = time.monotonic() + timeout_s
    seen, since = -1, time.monotonic()
    while time.monotonic() < deadline and rec.proc.poll() is None:
        report = rec.latest(Status.RECORDED)
        if report is not None and report.counters["messages"] != seen:
            seen, since = report.counters["messages"], time.monotonic()
        if report is not None and report.counters["tick"] >= last_tick and time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.05)
