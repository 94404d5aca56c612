"""cl_bridge: /stim/frame -> Cortical Labs' CL API -> /paddle/cmd (+ /bridge/stim, /bridge/spikes).

A managed (lifecycle) node, as ROS hardware drivers are:

    unconfigured --configure--> inactive --activate--> active
    configure   checks the layout and limits, opens the device (cl.open(): the CL1, or cl-sdk's simulator with
                the configured data source), creates the topics; refused: one line, a fault status, exit 1
    activate    the lifecycle publishers on; each frame is planned, checked and delivered, the window read, answered
    deactivate  stops all stimulation at once (neurons.interrupt on every channel); frames are then ignored and
                the publishers off; an interrupt that raises is an error (below)
    cleanup     the device closed, every topic removed: a later configure makes exactly one of each again
    shutdown    the same as deactivate then cleanup; error (a transition that raised) the same, then a fault
                status: each step is tried even if the one before it raised

Started by the orchestrator (`rig run --agent cl`), it configures and activates itself once its device is open
(parameter `autostart`, default true); on SIGINT / SIGTERM it deactivates and shuts down before it exits.
The per-frame work is the pure core cl_bridge.bridge.ClBridge; this file only wires topics and states.

Every frame is verified (the session's signature) before anything else is done with it. A fatal device fault
(cl_bridge.faults: an SDK error the table calls fatal, anything unexpected, the watchdog finding the device clock
or a read stalled) interrupts all stimulation at once, tells the orchestrator (status `fault`), which ends the
session INCOMPLETE naming it, and makes the bridge exit 1.
"""
from __future__ import annotations

import rig_interfaces.startup  # noqa: F401  first: run as a process, a stop during the imports below exits quietly
import math
import threading
import time
from functools import partial

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future

from cl_bridge.bridge import ANSWERED, BridgeStep, ClBridge, FrameHorizon
from cl_bridge.faults import ORDER_REASON, ClockWatchdog, describe
from cl_bridge.hardware import FRAME_US, WINDOW_US
from cl_bridge.motor import check_spike_counts, decode_motor
from cl_bridge.pulses import SKIP_LOST
from cl_bridge.realtime import IntervalAccount, SessionStamp, WindowReader
from rig_interfaces import contract as c
from rig_interfaces.config import bridge_settings, bridge_setup
from rig_interfaces.qos import rig_qos
from rig_interfaces.matching import wait_until_matched
from rig_interfaces.runtime import (authentic, counted_warning, declare_session_config, drain, session_trust,
                                    spin_node, status_pipe)
from rig_interfaces.seeding import session_streams
from rig_interfaces.services import LIFECYCLE_OPTIONS, LifecycleGuard, ParameterGuard
from rig_interfaces.status import Status
from rig_interfaces.stopping import StuckCallbackStopped
from stim_encoder.encoding import FrameKind

EXIT_DEVICE_FAULT = 1  # the bridge's exit code after a fatal device fault, or a refused start
FAULT_GRACE_S = 10.0  # after a fault, the orchestrator ends the session; a bridge nobody stops exits by itself


class ClBridgeNode(LifecycleNode):
    def __init__(self) -> None:
        super().__init__(c.CL_BRIDGE_NODE, **LIFECYCLE_OPTIONS)
        self.cfg = declare_session_config(self)
        self.settings = bridge_settings(self.cfg)
        self.layout = self.limits = None  # taken at configure: a layout the bridge must not use fails it
        self.realtime = self.declare_parameter("mode", "lockstep").value == "realtime"
        # the device's own recording goes to this folder (the session's; '' = none): cl_bridge.neural_record
        self.record_dir = self.declare_parameter("record_dir", "").value
        self.record = None
        self._device_info = None  # what the orchestrator was told of the device (metrics.json devices.agent)
        self.sim_clock = c.SimClock(self.cfg.tick_s)
        # the furthest a frame may lie ahead of the last frame answered as planned: the longest silence of a
        # session (the wait after a miss) and a second, growing with the time since that answer (FrameHorizon)
        wait_s = self.cfg.stimulation.miss_wait_s(self.cfg.condition)
        self.horizon = FrameHorizon(int(math.ceil((wait_s + 1.0) / self.cfg.tick_s)), self.cfg.tick_s)
        self.clock = time.monotonic  # the horizon's clock
        self.finished = Future()  # never completes unless the bridge cannot play: the orchestrator stops it
        self.exit_code = 0
        self.fault, self.fault_at = None, None  # why the bridge cannot play (a refused start, a device fault), once
        self._fault_lock, self._watch_stop = threading.Lock(), threading.Event()
        self.bad_input, self.refused_pulses, self.skipped_pulses = {}, {}, {}
        self.device_refused = {}  # the device's refusals by reason, taken when it is closed
        self.device, self.bridge, self.active = None, None, False
        self.cmd_pub = self.spikes_pub = self.stim_pub = self.frame_sub = None
        self._stim_sent = False  # whether this frame's pulses are on /bridge/stim already (_publish_stim)
        # REALTIME (cl_bridge.realtime): a reader that tiles the device's time, its timer, the session's stamps
        self.reader, self.read_timer, self.session_stamp = None, None, SessionStamp()
        self.read_account, self.realtime_summary = IntervalAccount(), None
        self.landing = None
        # rclpy's own parameter and lifecycle services are off (LIFECYCLE_OPTIONS): a request could reconfigure
        # the bridge, and an unregistered transition raised and killed it. Served instead: reads, and the
        # emergency stop (deactivate, shutdown, ~/emergency_stop), obeyed from anyone; everything else refused.
        self.stop_request = None
        self.parameter_guard = ParameterGuard(self, self.bad_input)
        self.lifecycle_guard = LifecycleGuard(self, self.bad_input, self.emergency_stop,
                                              lambda: self._state_machine.current_state)
        self.trust = session_trust(self)  # before configure: no frame is taken before the key is
        self.status = status_pipe(self, self.cfg)  # before configure too: a refused start is reported on it
        self.work_done, self.linked = 0, False  # commands sent: the heartbeat's count (rig.liveness)
        if self.declare_parameter("autostart", True).value:  # activate only an open device: activating an
            # unconfigured node is a transition the state machine does not have (RCLError)
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # ------------------------------------------------------------------ lifecycle
    def open_device(self):
        """The CL device, opened (a test overrides this to hand in a spy)."""
        from cl_bridge.device import ClDevice  # the only module that imports cl (Python >= 3.12)

        seed = int(session_streams(self.cfg.seed).agent.integers(2**31 - 1))
        layout = {"electrodes": {e: list(ch) for e, ch in self.layout.electrodes.items()},
                  "motor": {r: list(ch) for r, ch in self.layout.motor.items()}}
        device = ClDevice(seed, self.settings.source, accelerated=not self.realtime,
                          culture_config={"layout": layout, "plasticity": self.settings.plasticity,
                                          "model": self.settings.culture_model},
                          visualisation=self.settings.visualisation,
                          allowed_channels=self.layout.stimulable_channels, limits=self.limits,
                          lead_us=self.settings.lead_us)
        return device.open()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:  # the layout, and every setting and layout under which no pulse of the session could pass
            self.settings, self.layout, self.limits = bridge_setup(self.cfg)
        except ValueError as exc:
            return self._refuse_start(f"refused to start: {str(exc).removeprefix('cl bridge: ')}")
        try:
            self.device = self.open_device()
        except Exception as exc:  # no device, no session
            return self._refuse_start(f"cannot open the CL device: {type(exc).__name__}: {exc}")
        try:
            self.bridge = ClBridge(self.settings, self.layout, self.device, self.limits, realtime=self.realtime)
            self._create_endpoints()
        except Exception as exc:
            self._release()
            return self._refuse_start(f"cannot configure the bridge: {type(exc).__name__}: {exc}")
        self.get_logger().info(f"device open: source {self.settings.source}, "
                               f"{'realtime' if self.realtime else 'accelerated'} time")
        self._start_record()
        self._send_device_info()
        if hasattr(self.device, "timestamp"):
            self._start_watchdog()
        return TransitionCallbackReturn.SUCCESS

    def _start_record(self) -> None:
        """The neural record (agent.record, default on; raw samples with agent.record_raw), once the device is
        open and before the first frame; a device that cannot record plays on without it, saying so."""
        if not (self.settings.record and self.record_dir and hasattr(self.device, "start_record")):
            return
        mode = "realtime" if self.realtime else "lockstep"
        anchor = {"mode": mode, "tick_s": self.cfg.tick_s, "seed": self.cfg.seed, "config": self.cfg.digest(),
                  "condition": str(self.cfg.condition)}
        if not self.realtime:  # LOCKSTEP: tick 0's read window starts at origin - readout_lag, exactly
            anchor.update(tick=0, ts=self.device.window_start(0) - self.device.readout_lag)
        self.record = self.device.start_record(self.record_dir, self.settings.record_raw, anchor,
                                               attributes={"rig_session": self.cfg.digest(), "rig_mode": mode})
        if self.record is None:
            self.get_logger().warning("no neural record: the device could not start one (see the log above)")

    def _send_device_info(self) -> None:
        """The session's metadata: backend, system attributes, the neural record (sent again once it is closed)."""
        if not hasattr(self.device, "info"):
            return
        self._device_info = dict(self.device.info())
        if self.record is not None:
            self._device_info["neural_record"] = self.record.info()
        self.status.send(Status.DEVICE, device=self._device_info)

    def _stop_record(self, reason: str) -> None:
        """The neural record stopped and its file closed (bounded in time), then named in the metadata."""
        record, self.record = self.record, None
        if record is None:
            return
        try:
            info = record.stop(reason, faulted=self.fault is not None)
        except Exception as exc:  # never in the way of closing the device
            self.get_logger().error(f"stopping the neural record failed: {type(exc).__name__}: {exc}")
            return
        if self._device_info is not None:
            self._device_info["neural_record"] = info
            self.status.send(Status.DEVICE, device=self._device_info)
        self.get_logger().info(f"neural record {info.get('ended')}: {info['path']}")

    def _create_endpoints(self) -> None:
        """The topics come only with an open device: the game, which starts once a node takes /stim/frame and
        sends /paddle/cmd, never waits out the device's opening on its first tick. Lifecycle publishers: they
        publish only while the node is active."""
        qos = rig_qos()
        self.cmd_pub = self.create_lifecycle_publisher(c.import_type(c.CMD_TOPIC), c.CMD_TOPIC, qos)
        self.spikes_pub = self.create_lifecycle_publisher(c.import_type(c.BRIDGE_SPIKES_TOPIC),
                                                          c.BRIDGE_SPIKES_TOPIC, qos)
        self.stim_pub = self.create_lifecycle_publisher(c.import_type(c.BRIDGE_STIM_TOPIC), c.BRIDGE_STIM_TOPIC, qos)
        self.frame_sub = self.create_subscription(c.import_type(c.FRAME_TOPIC), c.FRAME_TOPIC, self.on_frame, qos)
        if self.realtime and hasattr(self.device, "read_windows"):  # every window read, frames or none
            self.reader = WindowReader(self.device, self._publish_window)
            self.read_timer = self.create_timer(WINDOW_US / 1e6, self._read_due)

    def _destroy_endpoints(self) -> None:
        pubs, sub, timer = (self.cmd_pub, self.spikes_pub, self.stim_pub), self.frame_sub, self.read_timer
        self.cmd_pub = self.spikes_pub = self.stim_pub = self.frame_sub = self.read_timer = None
        if timer is not None:
            self.destroy_timer(timer)
        self.linked = False  # new publishers wait for their readers again
        for pub in pubs:
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        if sub is not None:
            self.destroy_subscription(sub)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.device is None:
            return TransitionCallbackReturn.FAILURE
        ready = super().on_activate(state)  # the lifecycle publishers on, before the first frame is taken
        self.horizon.start(self.clock())
        if self.reader is not None:
            self.reader.reset()  # the next frame lays the read grid: the frames of a pause are gone
        self.active = ready == TransitionCallbackReturn.SUCCESS
        return ready

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        stopped = self._stop_stimulation()
        super().on_deactivate(state)  # the lifecycle publishers off
        # an interrupt that raised leaves stimulation unconfirmed: the error transition closes the device
        return TransitionCallbackReturn.SUCCESS if stopped else TransitionCallbackReturn.ERROR

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised or could not stop stimulation: stop it, close the device, remove the topics (each
        tried whatever the one before did), and end the session with a fault. -> unconfigured."""
        failures = self._release()
        self._end_with_fault("lifecycle error: stimulation interrupted and the device closed"
                             + (f" ({'; '.join(failures)})" if failures else ""))
        return TransitionCallbackReturn.SUCCESS

    def emergency_stop(self, request: str) -> None:
        """Obeyed at once, whoever asks: no pulse after the first line; the lifecycle goes to inactive, and the
        orchestrator, told through the status pipe, ends the session INCOMPLETE naming the request."""
        if not self._stop_stimulation():  # an interrupt that raised: closing the device is the stop that remains
            try:
                self._release_device()
            except Exception as exc:  # forgotten all the same; the stop goes on
                self.get_logger().error(f"closing the device after a failed interrupt raised: {exc}")
        if self._state_machine.current_state[1] == "active":
            try:
                self.trigger_deactivate()
            except Exception as exc:  # stimulation is stopped all the same
                self.get_logger().error(f"deactivate after the emergency stop failed: {exc}")
        if self.record is not None:
            self.record.event("emergency_stop", request=request)
        if self.stop_request is None:
            self.stop_request = request
            self.get_logger().error(f"emergency stop ({request}): stimulation stopped; the session ends")
            self.status.send(Status.STOPPED, request=request)

    def _stop_stimulation(self) -> bool:
        """-> whether the device confirmed the stop (its interrupt returned)."""
        self.active = False  # first: no frame handled after this line stimulates
        if self.bridge is not None:
            self.bridge.stop()  # and the rest of a hit burst held for later windows is dropped
        if self.device is None:
            return True
        try:
            self.device.interrupt_all()
        except Exception as exc:
            self.get_logger().error(f"could not interrupt stimulation: {type(exc).__name__}: {exc}")
            return False
        return True

    def _release_device(self) -> None:
        """Close the device (stops it and releases control); it is forgotten even if closing raised."""
        self._watch_stop.set()  # the watchdog watches an open device only
        self._stop_record(self.fault or self.stop_request or "the session's end")
        device, self.device = self.device, None
        if device is not None:
            self.device_refused = dict(getattr(device, "refused", {}))
            self.read_account = getattr(device, "read_account", self.read_account)
            self.landing = getattr(device, "landing", None)
            if self.reader is not None:
                self.realtime_summary = self._realtime_summary()
            device.close()

    def _release(self) -> list:
        """Stop stimulation, close the device, remove the topics: each step tried even if one before raised.
        -> what failed, one line each (each also logged)."""
        failures = [] if self._stop_stimulation() else ["interrupt failed"]
        for what, step in (("close the device", self._release_device),
                           ("remove the topics", self._destroy_endpoints)):
            try:
                step()
            except Exception as exc:
                failures.append(f"could not {what}: {type(exc).__name__}: {exc}")
                self.get_logger().error(failures[-1])
        self.bridge = None
        return failures

    def _refuse_start(self, reason: str) -> TransitionCallbackReturn:
        """One line in the log, a fault on the status pipe, exit 1: the orchestrator reports the reason."""
        self.get_logger().error(reason)
        self._end_with_fault(reason)
        return TransitionCallbackReturn.FAILURE

    def _end_with_fault(self, reason: str) -> None:
        with self._fault_lock:
            first = self.fault is None
            if first:
                self.fault, self.fault_at = reason, time.monotonic()
        if first:
            self.status.send(Status.FAULT, fault=reason)
        self.exit_code = EXIT_DEVICE_FAULT
        if not self.finished.done():
            self.finished.set_result(None)

    # ------------------------------------------------------------------ device faults
    def device_fault(self, text: str) -> None:
        """A fatal device fault (from a callback or the watchdog thread): stimulation interrupted at once (no plan
        runs after the first line), the orchestrator told, the session ends INCOMPLETE naming it, exit 1."""
        with self._fault_lock:
            if self.fault is not None:
                return
            self.fault, self.fault_at = text, time.monotonic()
        self.active = False
        device = self.device
        if device is not None and hasattr(device, "halt"):
            device.halt()
        elif device is not None:
            try:
                device.interrupt_all()
            except Exception as exc:
                self.get_logger().error(f"interrupt after the fault failed: {exc}")
        self.exit_code = EXIT_DEVICE_FAULT
        if self.record is not None:
            self.record.event("device_fault", fault=text)
        self.get_logger().error(f"{text}: stimulation interrupted; the session ends")
        self.status.send(Status.FAULT, fault=f"{text}: stimulation interrupted")

    def _start_watchdog(self) -> None:
        """One watchdog per opened device (a configure after a cleanup opens a new one)."""
        self._watch_stop = threading.Event()
        threading.Thread(target=self._watch_device, args=(self._watch_stop,), name="cl_bridge-watchdog",
                         daemon=True).start()

    def _watch_device(self, stop: threading.Event) -> None:
        """The watchdog thread: the device clock (REALTIME) and every read (LOCKSTEP) must move (faults.py)."""
        dog = ClockWatchdog(realtime=self.realtime)
        while not stop.wait(dog.sample_period_s):
            if self.fault is not None:
                no_listener = self.status.fd < 0 or self.status.broken
                if no_listener or time.monotonic() - self.fault_at > FAULT_GRACE_S:
                    if not self.finished.done():
                        self.finished.set_result(None)  # nobody ended the session: the bridge exits by itself
                    return
                continue
            device = self.device
            if device is None or not getattr(device, "is_open", True):
                continue
            try:
                ts = device.timestamp()
            except Exception as exc:
                if self.device is device and getattr(device, "is_open", True):  # not one closed meanwhile
                    self.device_fault(describe(exc, "reading the device clock"))
                continue
            stall = dog.observe(ts, time.monotonic(), getattr(device, "reading_since", None))
            if stall is not None:
                self.device_fault(f"device fault: {stall}")

    # ------------------------------------------------------------------ frames
    def on_frame(self, msg) -> None:
        if not authentic(self, self.trust, self.bad_input, c.FRAME_TOPIC, msg):
            return  # verified before anything else: a frame not from the session's encoder is never even parsed
        if self.fault is not None:
            return  # after a device fault nothing more reaches the device; the session is ending
        if not self.active:
            if self.stop_request is None:  # after an emergency stop the session's own frames are simply dropped
                counted_warning(self, self.bad_input, "frames_while_inactive", "ignored a frame: not active")
            return
        try:
            frame = c.frame_from_msg(msg, self.sim_clock)
        except c.MalformedMessage as exc:
            counted_warning(self, self.bad_input, "malformed_frames", f"ignored stimulation frame: {exc}")
            return
        if not self.horizon.admits(frame.tick, self.clock()):
            counted_warning(self, self.bad_input, "frames_too_far_ahead",
                            f"ignored a frame for tick {frame.tick}: beyond tick {self.horizon.limit(self.clock())}"
                            f" (the last answered was {self.horizon.last_answered})")
            return
        reason = self.cfg.envelope.violation(frame)
        if reason is not None:  # the rig's own envelope first, then every pulse against the CL limits
            counted_warning(self, self.bad_input, "refused_frames", f"refused a stimulation frame: {reason}")
            return
        self._stim_sent = False
        report = partial(self._publish_stim, frame.kind, msg.header.stamp)  # /bridge/stim while the window is made
        try:
            if self.realtime and self.reader is not None:  # cl_bridge.realtime: stimulated in the next window,
                # no pulse before the last plan run, answered from the latest window of the tiling
                step = self._realtime_step(frame, msg.header.stamp, report)
            elif self.realtime:  # a device without read_windows (a test's): the latest window, read by the frame
                step = self.bridge.on_frame(frame, self.device.next_window_start(),
                                            read_ts=self.device.latest_window_start(), before_read=report)
            else:  # LOCKSTEP on the simulator's accelerated time: tick k's window is origin + k * 1500 frames
                step = self.bridge.on_frame(frame, self.device.window_start(frame.tick), before_read=report)
        except ValueError as exc:  # a tick gone back, a second sensory frame of one tick: nothing is delivered,
            # but an answered frame is answered (from its window, or 'stay' if the device no longer has it)
            counted_warning(self, self.bad_input, "unplayable_frames", f"stimulation not given: {exc}")
            step = self._answer_unplanned(frame)
        except Exception as exc:  # the device: an SDK error the fault table calls fatal, or one nobody foresaw
            self.device_fault(describe(exc, "stimulating and reading"))
            return
        except StuckCallbackStopped as cut:  # a stop came while the device held this frame (a stalled read) and
            # its grace ran out: the node ends now; said here in one line, not as the executor's stack
            self.get_logger().warning(f"stopped while the device held tick {frame.tick}'s frame ({cut})")
            return
        else:
            if frame.kind in ANSWERED:
                self.horizon.answered(frame.tick, self.clock())
            if self.record is not None:  # the rally's start, a hit, a miss into the neural record's events
                self.record.on_frame(frame.kind.value, frame.tick, len(step.delivered), self._tick_ts)
        self._publish(step, frame.kind, msg.header.stamp)

    def _realtime_step(self, frame, stamp, report) -> BridgeStep:
        arrival = self.device.timestamp()
        if self.session_stamp.anchor is None:  # once: /bridge/spikes' time axis, and the neural record's with it
            stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            self.session_stamp.set_anchor(stamp_ns, arrival)
            if self.record is not None:
                self.record.event("clock_anchor", tick=frame.tick, ts=arrival, stamp_ns=stamp_ns)
        self.reader.arrived(arrival)
        window_start, floor = self.device.ordered_window_start()
        step = self.bridge.on_frame(frame, window_start, read=self.reader.answer_counts, floor_ts=floor,
                                    before_read=report)
        first = window_start + min(p.at_us for p in step.delivered) // FRAME_US if step.delivered else None
        self.reader.stimulated(arrival, window_start, first)
        return step

    def _read_due(self) -> None:
        """The timer: windows no frame asked for (the wait after a miss) are read and published too."""
        if not self.active or self.fault is not None or self.reader is None or self.device is None:
            return
        try:
            self.reader.catch_up()
        except Exception as exc:
            self.device_fault(describe(exc, "reading"))

    def _publish_window(self, counts, window_end: int) -> None:
        """One read window's counts, once, stamped with the session's time at its end."""
        if self.spikes_pub is None or self.session_stamp.anchor is None:
            return
        if self.session_stamp.before_anchor(window_end):
            return  # the first window ends before the session's first frame: read (counted), not the session's
        self._link()
        from builtin_interfaces.msg import Time

        ns = self.session_stamp.stamp_ns(window_end)
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        self.spikes_pub.publish(self.trust.sign(c.BRIDGE_SPIKES_TOPIC, c.spikes_to_msg(counts, stamp)))

    def _realtime_summary(self) -> dict:
        refused = dict(self.device_refused)
        summary = self.reader.figures.summary(self.read_account, refused, dict(self.skipped_pulses), ORDER_REASON,
                                              SKIP_LOST, self.reader.tiler.skipped_frames)
        if self.landing is not None:  # the SDK's own record of the pulses it gave, against their plans
            summary.update(self.landing.summary())
        self.get_logger().info(f"realtime timing: {summary}")
        return summary

    def _link(self) -> None:
        if not self.linked:  # once: the game and the recorder take the commands, the recorder the neural topics
            wait_until_matched(self, ((self.cmd_pub, 2), (self.spikes_pub, 1), (self.stim_pub, 1)))
            self.linked = True

    def _tick_ts(self, tick: int) -> int:
        """The device timestamp tick `tick` starts at: LOCKSTEP its read window's first frame, REALTIME now."""
        if self.realtime:
            return self.device.timestamp()
        return self.device.window_start(tick) - self.device.readout_lag

    def _answer_unplanned(self, frame):
        if self.realtime and self.reader is not None:
            try:
                if FrameKind(frame.kind) not in ANSWERED:
                    return BridgeStep(None, [], {}, None)
                return BridgeStep(decode_motor(check_spike_counts(self.reader.answer_counts()), self.layout),
                                  [], {}, None)
            except Exception as exc:
                counted_warning(self, self.bad_input, "unread_windows", f"window not readable, answered stay: {exc}")
                return BridgeStep(0.0, [], {}, None)
        read_ts = self.device.latest_window_start() if self.realtime else self.device.window_start(frame.tick)
        try:
            return self.bridge.answer_unplanned(frame, read_ts)
        except Exception as exc:  # e.g. a window older than the device's buffer
            counted_warning(self, self.bad_input, "unread_windows", f"window not readable, answered stay: {exc}")
            return BridgeStep(0.0 if frame.kind in ANSWERED else None, [], {}, None)

    def _publish(self, step, kind: FrameKind, stamp) -> None:
        for reason, n in step.refused.items():
            self.refused_pulses[reason] = self.refused_pulses.get(reason, 0) + n
            self.get_logger().warning(f"refused {n} pulse(s) before the SDK: {reason}", throttle_duration_sec=5)
        for reason, n in step.skipped.items():  # not planned by design (e.g. sensory pulses inside a hit burst)
            self.skipped_pulses[reason] = self.skipped_pulses.get(reason, 0) + n
        self._link()
        sign = self.trust.sign
        if step.motor is not None:  # first: the game waits for it (LOCKSTEP) and plays its next tick while the
            # two neural topics, which nobody in the loop waits for, are signed and published
            if self.reader is not None and self.device is not None:  # REALTIME: window end -> command
                self.reader.command_sent(self.device.timestamp())
            self.cmd_pub.publish(sign(c.CMD_TOPIC, c.motor_to_msg(step.motor, stamp)))
            self.work_done += 1  # commands sent: the heartbeat's count (rig.liveness)
        if step.delivered and not self._stim_sent:  # a frame that reads nothing: its pulses are reported here
            self._publish_stim(kind, stamp, step.delivered)
        if step.spike_counts is not None:
            self.spikes_pub.publish(sign(c.BRIDGE_SPIKES_TOPIC, c.spikes_to_msg(step.spike_counts, stamp)))

    def _publish_stim(self, kind: FrameKind, stamp, delivered) -> None:
        """The pulses one frame gave, on /bridge/stim: before its window is read where the frame reads one (the
        bridge's before_read), so that signing and sending them overlaps the device making the window rather
        than the game's next tick; after it, in _publish, where it reads none."""
        self._link()
        self.stim_pub.publish(self.trust.sign(c.BRIDGE_STIM_TOPIC, c.stim_to_msg(
            [c.DeliveredPulse(p.channel, p.at_us, p.phase_us, p.current_uA) for p in delivered], kind, stamp)))
        self._stim_sent = True

    def close(self) -> None:
        """At the end of the session: stimulation stopped first, the last answers acknowledged, then the device
        closed and the topics removed (shutdown), then what was refused reported."""
        self._watch_stop.set()
        self._stop_stimulation()
        drain([p for p in (self.cmd_pub, self.spikes_pub, self.stim_pub) if p is not None])
        if self.device is not None or self.cmd_pub is not None:
            try:
                self.trigger_shutdown()
            except Exception:  # after SIGINT the context is gone and the transition cannot be announced: the
                # device is stopped and closed all the same, which is what shutdown is for
                self._release()
        # refused pulses are reported with the node's bad input; the orchestrator does not count them as
        # contamination (a gain that maps the rig's own frames over 3 uA is a configuration, not an attack)
        bad = dict(self.bad_input, **{f"refused_pulses:{r}": n for r, n in self.refused_pulses.items()})
        # the device's own refusals by reason (the SDK's per-plan rejections, plans out of order, late ones)
        bad.update({f"refused_pulses:device: {r}": n for r, n in self.device_refused.items()})
        if self.realtime_summary is not None:  # metrics.json devices.agent.realtime (docs/cl_bridge.md)
            self.status.send(Status.DEVICE, device=dict(self._device_info or {}, realtime=self.realtime_summary))
        self.status.send(Status.DONE, bad_input=bad)
        self.get_logger().info(f"cl_bridge done; bad input {self.bad_input}; refused pulses {self.refused_pulses}; "
                               f"pulses not planned by design {self.skipped_pulses}")


def main(args=None) -> int:
    return spin_node(ClBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
