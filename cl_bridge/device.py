"""The CL device: the only module of the bridge that imports Cortical Labs' `cl` (cl-sdk >= 1.0.0, Python >= 3.12).

What it does for the bridge, per 60 ms rig window [ws, ws + 1500) in 25 kHz CL frames (40 us each):
    stimulate(pulses, ws)          every pulse re-checked by cl_bridge.safety (the last line of defence), then
                                   placed at exactly ws + at_us on the device's timeline
    read_spike_counts(ws, 1500)    the window's spikes per channel, as a (64,) int64 array

How a pulse lands at an exact timestamp (measured on cl-sdk 1.0.0's simulator, docs/culture.md "Timing"):
`neurons.stim(ch, design, lead_time_us=L)` starts at max(now, channel busy-until) + L, and a channel stays busy
for ~5 ms after each pulse, so a second pulse on the same channel inside one window would slide by that busy
time. A stim plan run at an absolute timestamp does not slide: `plan.run(at_timestamp=T - L)` with
`plan.stim(ch, design, lead_time_us=L)` lands at T whenever T - L is after the channel's busy time, which the
200 Hz limit of the safety gate guarantees. The SDK keeps time at 50 kHz inside (20 us steps) while
`at_timestamp` counts 25 kHz frames, so L = lead_us or lead_us + 20 us, chosen to make T - L a whole frame.
One plan per distinct onset carries all its channels, one `plan.stim` per channel (a multi-channel ChannelSet
would make the SDK insert a sync).

A pulse at the very start of a window (at_us = 0) must be commanded `lead_us` before the window starts, but in
accelerated time the simulator stands exactly at the window's start when the bridge stimulates it (it has just
read the previous window). So the device reads each window `readout_lag` frames early (lead_us rounded up to
whole frames: 2 frames = 80 us): read_spike_counts(ws, n) counts the spikes of [ws - lag, ws - lag + n). No
evoked spike comes within 80 us of its pulse (latencies are milliseconds), so the window a pulse's response
falls in is unchanged, and the first window starts `lag` frames after the device's first timestamp so that it
never reaches before the recording.

In accelerated time (CL_SDK_ACCELERATED_TIME=1) the simulator's producer only advances when the program reads,
and delivers each committed stim to the data source before it produces the block that contains the stim, so
spikes evoked by a window's pulses can fall inside the same window. Reading a window far ahead (the rig's 9.7 s
after a miss) makes the producer generate the whole gap: cheap with a light source (about 7 ms for 9.7 s of a
trivial source, 0.5 s with the SDK's noise source, measured here), so the device simply reads through gaps.

In realtime the device's clock runs on its own: stimulate at a window that starts at least `lead_us` in the
future, no pulse before the last plan run (`ordered_window_start`, cl_bridge.realtime), and read the windows of
a grid that tiles the clock (`read_windows`); `next_window_start` and `latest_window_start` remain for a caller
without the tiling.

Plans run in timestamp order (cl-sdk documents RunTimestampOrderError for a plan run at a timestamp not newer
than one already queued). One plan per distinct run timestamp carries every pulse that starts then. In
accelerated time the plans of a window are held until the window is read (or another window is stimulated),
then run in timestamp order: a hit's burst and the sensory frame of the same tick stimulate one window in two
calls, the second with earlier onsets. In realtime each call runs at once and a plan that would not be newer
than the last one run is refused before the SDK and counted (faults.ORDER_REASON). The SDK's per-plan
rejections (a full channel queue, the sync and deferred-interrupt limits) are counted as refused pulses; every
other error it raises is left to the node, which ends the session on it (cl_bridge.faults).

Hardware or simulator (`cl.is_simulator()`, asked once at open): on hardware the device refuses accelerated time
(LOCKSTEP) and the simulator's data sources with one line, never sets cl-sdk's simulator environment and never
imports `cl.sim`; `info()` gives the backend and `cl.get_system_attributes()` for the session's metadata.
"""
from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections import Counter
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from cl_bridge.hardware import (CHANNEL_COUNT, FORBIDDEN_CHANNELS, FRAME_US, FRAMES_PER_SECOND, FRAMES_PER_WINDOW,
                                MIN_LEAD_US, SIMULATOR_STEP_US)
from cl_bridge.faults import ORDER_REASON, FaultKind, fault_kind, pulse_refusal_reason
from cl_bridge.realtime import (RUN_GUARD_FRAMES, IntervalAccount, LandingAccount, order_floor,
                                stim_window_start)
from cl_bridge.safety import ClLimits, PulseGate
from cl_bridge.settings import CULTURE_SOURCE, DEVICE_SOURCE, NOISE_SOURCE

__all__ = ["ClDevice", "DeviceError", "FRAMES_PER_SECOND", "FRAME_US", "FRAMES_PER_WINDOW", "CHANNEL_COUNT",
           "SOURCES", "device_seeds"]

_log = logging.getLogger("cl_bridge.device")

SOURCES = (DEVICE_SOURCE, NOISE_SOURCE, CULTURE_SOURCE)  # device: its own data (a CL1's neurons; the simulator's default)
SIMULATED_SOURCES = (NOISE_SOURCE, CULTURE_SOURCE)  # refused on hardware
CULTURE_FACTORY = "cl_bridge.culture_source:make_source"

# The cl-sdk environment the device owns while open (read by cl when a Neurons object is made)
_ENV_ACCELERATED = "CL_SDK_ACCELERATED_TIME"
_ENV_VISUALISATION = "CL_SDK_VISUALISATION"
_ENV_SEED = "CL_SDK_RANDOM_SEED"
_ENV_REPLAY_OFFSET = "CL_SDK_REPLAY_START_OFFSET"


class DeviceError(RuntimeError):
    """The device cannot do what was asked (not open, cl missing, bad argument): one line, says what to do."""


def device_seeds(seed: int) -> Tuple[int, int]:
    """(cl-sdk noise seed, culture seed) from one session-derived seed, as independent streams."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DeviceError(f"device seed must be an integer >= 0, got {seed!r}")
    sdk, culture = np.random.SeedSequence(int(seed)).spawn(2)
    return int(sdk.generate_state(1)[0] % 2**31), int(culture.generate_state(1)[0] % 2**31)


def _stimmable_channels() -> Tuple[int, ...]:
    return tuple(c for c in range(CHANNEL_COUNT) if c not in FORBIDDEN_CHANNELS)


class _PlainDesign(tuple):
    """StimDesign's positional form (d1, c1, d2, c2), for an injected neurons object when cl is absent."""

    def __new__(cls, *args):
        return super().__new__(cls, args)


class ClDevice(AbstractContextManager):
    """One CL device (the simulator, or a CL1 through the same API), opened for one session.

    `ClDevice(seed, source, accelerated, culture_config, visualisation)` opens cl itself in `open()`;
    `ClDevice.around(neurons, ...)` wraps an already-open neurons-like object (a spy in tests). Either way every
    pulse passes this device's own PulseGate before any SDK call, and what it refuses is only counted
    (`refused`, reason -> count) and logged, never raised.
    """

    frames_per_window = FRAMES_PER_WINDOW
    frame_us = FRAME_US

    def __init__(self, seed: int = 0, source: str = DEVICE_SOURCE, accelerated: bool = True,
                 culture_config: Optional[Mapping[str, Any]] = None, visualisation: bool = False, *,
                 allowed_channels: Optional[Iterable[int]] = None, limits: Optional[ClLimits] = None,
                 lead_us: int = MIN_LEAD_US) -> None:
        if source not in SOURCES:
            raise DeviceError(f"unknown data source {source!r}; choose one of {', '.join(SOURCES)}")
        if (isinstance(lead_us, bool) or not isinstance(lead_us, int) or lead_us < MIN_LEAD_US
                or lead_us % SIMULATOR_STEP_US):
            raise DeviceError(f"lead_us must be an integer >= {MIN_LEAD_US} on the {SIMULATOR_STEP_US} us grid, "
                              f"got {lead_us!r}")
        self.seed = seed
        self.sdk_seed, self.culture_seed = device_seeds(seed)
        self.source = source
        self.accelerated = bool(accelerated)
        self.culture_config = dict(culture_config or {})
        self.visualisation = bool(visualisation)
        self.lead_us = lead_us
        self.allowed_channels = tuple(sorted(set(allowed_channels))) if allowed_channels is not None \
            else _stimmable_channels()
        self.limits = limits if limits is not None else ClLimits()
        self._gate = PulseGate(self.limits, self.allowed_channels)
        self.refused: Counter = Counter()
        self.delivered_total = 0
        self.last_stims: List[Tuple[int, int]] = []  # (timestamp, channel) the last read saw delivered
        self.last_delivered: List = []  # the pulses the last stimulate() handed to the SDK
        self.origin: Optional[int] = None
        self._neurons = None
        self._context = None  # the cl.open() context manager while this device owns it
        self._design: Callable[..., Any] = _PlainDesign
        self._channel_set: Optional[Callable[..., Any]] = None
        self._designs: Dict[Tuple[float, float], Any] = {}
        self.simulator: Optional[bool] = None  # cl.is_simulator(), asked at open (None: not opened through cl)
        self.system_attributes: Dict[str, Any] = {}
        self.sdk_version = ""
        # plans: run in timestamp order, held per window in accelerated time; `halted` (a fault) stops them all
        self._lock = threading.RLock()  # stimulation vs halt() from the node's watchdog thread
        self._pending: Dict[int, List[Tuple[Any, int]]] = {}  # run timestamp -> [(pulse, lead_us)], one window
        self._pending_window: Optional[int] = None
        self._last_run_at: Optional[int] = None
        self.halted = False
        self.reading_since: Optional[float] = None  # monotonic time the pending read started (the watchdog's)
        self._restore_publisher: Optional[Callable[[], None]] = None  # sim_waits.quiet_stim_publisher's undo
        self.read_account = IntervalAccount()  # REALTIME: the frames read_windows() has read (coverage)
        self.landing = LandingAccount()  # REALTIME: the pulses given, as the SDK records them, against their plans
        self.record = None  # the device's own recording (cl_bridge.neural_record), once started
        self.before_read: Optional[Callable[[int], None]] = None  # the record's pace, in accelerated time

    # ------------------------------------------------------------------------------------------ lifecycle
    @classmethod
    def around(cls, neurons, *, accelerated: bool = True, allowed_channels: Optional[Iterable[int]] = None,
               limits: Optional[ClLimits] = None, lead_us: int = MIN_LEAD_US, stim_design: Optional[Callable] = None,
               channel_set: Optional[Callable] = None) -> "ClDevice":
        """A device around an open neurons-like object. It needs `timestamp()`, `create_stim_plan()` (whose plan
        has `stim(channel, design, lead_time_us=)` and `run(at_timestamp=)`), `read(n, from, analysis=True)`
        and `interrupt(channels)`. `stim_design(d1, c1, d2, c2)` builds a design: cl.StimDesign when cl imports,
        else a plain tuple; `channel_set(*channels)` likewise (cl.ChannelSet, else a tuple)."""
        device = cls(0, DEVICE_SOURCE, accelerated, allowed_channels=allowed_channels, limits=limits, lead_us=lead_us)
        sdk = _try_import_cl()
        device._design = stim_design or (sdk.StimDesign if sdk else _PlainDesign)
        device._channel_set = channel_set or (sdk.ChannelSet if sdk else (lambda *chs: tuple(chs)))
        device._neurons = neurons
        device.origin = int(neurons.timestamp()) + device.readout_lag
        return device

    def open(self) -> "ClDevice":
        """Configure cl-sdk's environment (seeds, time, visualisation, data source), open the device and take
        the timestamp origin. cl is imported here, so this module imports without it."""
        if self._neurons is not None:
            raise DeviceError("device already open")
        cl = _try_import_cl()
        if cl is None:
            raise DeviceError("cl-sdk is not installed: the CL bridge needs Python >= 3.12 with "
                              "`pip install 'cl-sdk>=1.0.0,<1.1'` (the project's `cl` extra)")
        self.simulator = self._ask_simulator(cl)
        self.sdk_version = _sdk_version()
        if self.simulator:
            self._configure_environment()
            self._choose_simulated_source()
            if self.accelerated:  # the reader's wait for the producer sleeps rather than spins (sim_waits)
                from cl_bridge.sim_waits import install_simulator_waits

                install_simulator_waits(("cl._sim._data_buffer",))
        else:  # a CL1: the data are the neurons'; nothing of cl.sim is imported or configured
            if self.accelerated:
                raise DeviceError("LOCKSTEP needs cl-sdk's simulator (accelerated time); on a CL1 play in REALTIME "
                                  "(rig run --agent cl --realtime)")
            if self.source in SIMULATED_SOURCES:
                raise DeviceError(f"data source {self.source!r} is the simulator's; on a CL1 the data are the "
                                  f"neurons': leave agent.source at 'device'")
            if self.visualisation:
                raise DeviceError("the visualisation server is cl-sdk's simulator's; on a CL1 leave "
                                  "agent.visualisation off")
        try:
            self.system_attributes = dict(cl.get_system_attributes())
        except Exception as error:  # recorded as such: the session goes on without them
            self.system_attributes = {"error": f"{type(error).__name__}: {error}"}
        self._design, self._channel_set = cl.StimDesign, cl.ChannelSet
        self._context = cl.open()
        self._neurons = self._context.__enter__()
        if self.simulator and self.accelerated:  # the SDK's heartbeat thread does not poll for the stims that
            # read() publishes itself; put back at close (sim_waits)
            from cl_bridge.sim_waits import quiet_stim_publisher

            self._restore_publisher = quiet_stim_publisher()
        self.origin = int(self._neurons.timestamp()) + self.readout_lag
        _log.info("CL device open: %s, source=%s accelerated=%s origin=%d",
                  "simulator" if self.simulator else "hardware", self.source, self.accelerated, self.origin)
        return self

    @staticmethod
    def _ask_simulator(cl) -> bool:
        ask = getattr(cl, "is_simulator", None)
        if not callable(ask):
            raise DeviceError("this cl package has no is_simulator(): the bridge needs cl-sdk >= 1.0.0, < 1.1")
        return bool(ask())

    def info(self) -> Dict[str, Any]:
        """What the session's metadata records of the device: its backend, cl-sdk's version, its system attributes."""
        backend = {True: "simulator", False: "hardware", None: "unknown"}[self.simulator]
        return {"backend": backend, "cl_sdk": self.sdk_version, "source": self.source if self.simulator else DEVICE_SOURCE,
                "accelerated": self.accelerated, "system_attributes": _plain(self.system_attributes)}

    def _choose_simulated_source(self) -> None:
        """Simulator only: register the data source (cl.sim is imported here and nowhere else in this module)."""
        import cl.sim as cl_sim

        if self.source == "culture":
            from cl_bridge.culture_source import make_source

            config = dict(self.culture_config)
            config["seed"] = self.culture_seed
            try:  # here, with its one-line message, rather than as a failure inside the simulator's subprocess
                make_source(**config)
            except (TypeError, ValueError) as error:
                raise DeviceError(f"bad culture config: {error}") from None
            cl_sim.set_simulator_data_source(CULTURE_FACTORY, config=config,
                                             metadata=cl_sim.SimulatorDataSourceMetadata(channel_count=CHANNEL_COUNT))
        else:  # 'device' and 'noise': the SDK's own default source
            cl_sim.clear_simulator_data_source()

    def _configure_environment(self) -> None:
        os.environ[_ENV_ACCELERATED] = "1" if self.accelerated else "0"
        os.environ[_ENV_VISUALISATION] = "1" if (self.visualisation and not self.accelerated) else "0"
        os.environ[_ENV_SEED] = str(self.sdk_seed)
        os.environ[_ENV_REPLAY_OFFSET] = "0"
        if self.source == "culture":
            # the simulator's producer is a subprocess that imports the culture source by name: make sure it
            # finds this package even when the project is run from a checkout rather than installed
            root = str(Path(__file__).resolve().parent.parent)
            paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
            if root not in paths:
                os.environ["PYTHONPATH"] = os.pathsep.join([root, *paths])
            if root not in sys.path:
                sys.path.insert(0, root)

    def start_record(self, directory: str, raw_samples: bool, anchor: Mapping[str, Any],
                     attributes: Optional[Mapping[str, Any]] = None):
        """The device's own recording of the session (cl_bridge.neural_record: spikes, stimulations, the rig's
        events; raw samples only if asked), paced by every read in accelerated time. -> the record, or None where
        the device cannot record (logged)."""
        from cl_bridge.neural_record import start_record

        anchor = dict(anchor, origin=self.origin, readout_lag=self.readout_lag, frames_per_window=FRAMES_PER_WINDOW,
                      frames_per_second=FRAMES_PER_SECOND)
        self.record = start_record(self._neurons, directory, raw_samples=raw_samples, accelerated=self.accelerated,
                                   simulator=bool(self.simulator), anchor=anchor, attributes=dict(attributes or {}))
        if self.record is not None and self.accelerated:
            self.before_read = self.record.pace
        return self.record

    def close(self) -> None:
        """Stop all stimulation and release the device. Safe to call twice."""
        if self._neurons is None:
            return
        if self.record is not None:  # before cl.open()'s context ends (its close would stop it without a bound)
            self.before_read = None
            self.record.stop("device closed", faulted=self.halted)
        try:
            self.interrupt_all()
        except Exception as error:  # a broken device is still released (below), and the caller told
            _log.error("interrupt at close failed: %s: %s", type(error).__name__, error)
            raise
        finally:
            context, self._context, self._neurons = self._context, None, None
            restore, self._restore_publisher = self._restore_publisher, None
            try:
                if context is not None:
                    context.__exit__(None, None, None)
            finally:
                if restore is not None:
                    restore()

    def __enter__(self) -> "ClDevice":
        return self.open() if self._neurons is None else self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._neurons is not None

    def _require_open(self):
        if self._neurons is None:
            raise DeviceError("device is not open: call open() first")
        return self._neurons

    # ------------------------------------------------------------------------------------------ clock
    def timestamp(self) -> int:
        """The device's current timestamp (25 kHz frames)."""
        return int(self._require_open().timestamp())

    @property
    def readout_lag(self) -> int:
        """Frames by which each read trails the stimulated window (see the module docstring)."""
        return -(-self.lead_us // FRAME_US)

    def window_start(self, tick: int) -> int:
        """The first frame of rig tick `tick`'s window in lockstep: origin + tick * 1500."""
        if self.origin is None:
            raise DeviceError("device is not open: call open() first")
        return self.origin + int(tick) * FRAMES_PER_WINDOW

    def next_window_start(self, margin_us: int = 1000) -> int:
        """REALTIME: a window start at which every pulse (at_us >= 0, lead <= lead_us) can still be placed,
        `margin_us` after the earliest possible one so that the clock's advance while the pulses are queued
        does not make the first of them late."""
        return self.timestamp() + self.readout_lag + -(-int(margin_us) // FRAME_US)

    @property
    def last_run_at(self) -> Optional[int]:
        """The run timestamp of the last plan handed to the SDK (None before the first)."""
        return self._last_run_at

    def ordered_window_start(self) -> Tuple[int, Optional[int]]:
        """REALTIME: (the next window to stimulate, the earliest onset in it): its first pulse can still be
        placed, and no pulse before the floor, so every plan runs after the last one run (cl_bridge.realtime)."""
        return (stim_window_start(self.timestamp(), self.readout_lag),
                order_floor(self._last_run_at, self.readout_lag))

    def latest_window_start(self, n_frames: int = FRAMES_PER_WINDOW) -> int:
        """REALTIME: the start of the latest complete window of n_frames (readable without waiting)."""
        return self.timestamp() - int(n_frames) + self.readout_lag

    # ------------------------------------------------------------------------------------------ stimulation
    def stimulate(self, pulses: Sequence, window_start_ts: int) -> int:
        """Deliver `pulses` (cl_bridge.pulses.Pulse: at_us from the window's start) in the window that starts at
        CL frame `window_start_ts`. Returns how many were handed to the SDK (in accelerated time: accepted for the
        window's plans, run when it is read); the rest are counted in `refused` (reason -> count) and logged.
        Never raises for a refused pulse; an SDK error that is not a per-plan rejection (cl_bridge.faults) is
        raised for the node to end the session on."""
        neurons = self._require_open()
        self.last_delivered = []
        if not pulses:
            return 0
        window_start_ts = int(window_start_ts)
        admitted, refused = self._gate.admit(list(pulses), window_start_ts * FRAME_US)
        self._count_refused(refused)
        by_run: Dict[int, List[Tuple[Any, int]]] = {}
        misplaced = 0
        for pulse in admitted:
            at_us, lead = int(round(pulse.at_us)), int(getattr(pulse, "lead_us", self.lead_us))
            if at_us < 0 or at_us % SIMULATOR_STEP_US or lead < MIN_LEAD_US or lead % SIMULATOR_STEP_US:
                misplaced += 1  # cannot be placed exactly: never shifted silently
                continue
            lead += (at_us - lead) % FRAME_US  # 0 or 20 us more, so that the run timestamp is a whole frame
            by_run.setdefault(window_start_ts + (at_us - lead) // FRAME_US, []).append((pulse, lead))
        if misplaced:
            self._count_refused({"placement": misplaced})
        with self._lock:
            if self.halted:
                self._count_refused({"device halted by a fault": sum(len(g) for g in by_run.values())})
                return 0
            if not self.accelerated:
                delivered = self._run_plans(neurons, by_run)
                self.delivered_total += delivered
                for pulse in self.last_delivered:  # REALTIME: read_windows() checks them against the record
                    self.landing.planned(window_start_ts + int(round(pulse.at_us)) // FRAME_US, int(pulse.channel))
                return delivered
            # accelerated time: held with the window's other plans until it is read, then run in timestamp order
            if self._pending_window is not None and self._pending_window != window_start_ts:
                self.flush()
            self._pending_window = window_start_ts
            accepted = 0
            for run_at, group in by_run.items():
                self._pending.setdefault(run_at, []).extend(group)
                self.last_delivered.extend(p for p, _ in group)
                accepted += len(group)
            self.delivered_total += accepted
            return accepted

    def flush(self) -> int:
        """Run the plans held for the current window (accelerated time), in timestamp order. -> pulses run."""
        with self._lock:
            pending, self._pending, self._pending_window = self._pending, {}, None
            if not pending or self.halted or self._neurons is None:
                return 0
            last = self.last_delivered
            run = self._run_plans(self._neurons, pending)
            self.last_delivered = last  # what the last stimulate() accepted, for its caller
            return run

    def _run_plans(self, neurons, by_run: Mapping[int, List[Tuple[Any, int]]]) -> int:
        """One plan per run timestamp, in increasing order, none at or before the last one run and none in the
        past; the SDK's per-plan rejections counted. -> pulses handed to the SDK."""
        now = int(neurons.timestamp())
        guard = 0 if self.accelerated else RUN_GUARD_FRAMES  # REALTIME: the clock moves on during the call
        delivered = late = out_of_order = 0
        for run_at in sorted(by_run):
            group = by_run[run_at]
            if run_at < now + guard:
                late += len(group)  # the SDK would run it now, i.e. late: refuse instead
                continue
            if self._last_run_at is not None and run_at <= self._last_run_at:
                out_of_order += len(group)  # the SDK would raise RunTimestampOrderError: never asked
                continue
            plan = neurons.create_stim_plan()
            for pulse, lead in group:
                plan.stim(int(pulse.channel), self._design_for(pulse), lead_time_us=lead)
            if guard and run_at < int(neurons.timestamp()) + guard:  # REALTIME: the clock moved while it was built
                late += len(group)
                continue
            try:
                plan.run(at_timestamp=run_at)
            except ValueError as error:  # the SDK's own limits: the gate should make this unreachable
                self._count_refused({"sdk": len(group)})
                _log.error("cl-sdk refused %d pulse(s) at %d: %s", len(group), run_at, error)
                continue
            except Exception as error:
                if fault_kind(error) == FaultKind.FATAL:
                    raise
                self._count_refused({pulse_refusal_reason(error): len(group)})  # one plan rejected; plays on
                _log.error("cl-sdk rejected a plan of %d pulse(s) at %d: %s: %s", len(group), run_at,
                           type(error).__name__, error)
                continue
            self._last_run_at = run_at
            delivered += len(group)
            self.last_delivered.extend(p for p, _ in group)
        if late:
            self._count_refused({"late": late})
        if out_of_order:
            self._count_refused({ORDER_REASON: out_of_order})
        return delivered

    def halt(self) -> None:
        """A fault: no plan runs after this line (held ones are dropped), and all stimulation is interrupted.
        Safe from another thread (the node's watchdog) and on a broken device (the interrupt is best effort)."""
        with self._lock:
            self.halted = True
            self._pending, self._pending_window = {}, None
            if self._neurons is not None:
                try:
                    self.interrupt_all()
                except Exception as error:
                    _log.error("interrupt after a fault failed: %s: %s", type(error).__name__, error)

    def _design_for(self, pulse):
        key = (float(pulse.phase_us), float(pulse.current_uA))
        design = self._designs.get(key)
        if design is None:
            width, current = int(round(pulse.phase_us)), abs(float(pulse.current_uA))
            design = self._design(width, -current, width, current)  # cathodic first, balanced
            self._designs[key] = design
        return design

    def _count_refused(self, refused: Mapping[str, int]) -> None:
        for reason, count in refused.items():
            if count:
                self.refused[reason] += int(count)
                _log.warning("refused %d pulse(s): %s", count, reason)

    def interrupt_all(self) -> None:
        """Stop all stimulation at once: cancel what is queued and interrupt what is running, on every channel
        this device may stimulate."""
        neurons = self._require_open()
        make_set = self._channel_set or (lambda *chs: tuple(chs))
        with self._lock:
            self._pending, self._pending_window = {}, None  # nothing planned before a stop runs after it
            neurons.interrupt(make_set(*self.allowed_channels))

    # ------------------------------------------------------------------------------------------ recording
    def read_spike_counts(self, from_ts: int, n_frames: int = FRAMES_PER_WINDOW) -> np.ndarray:
        """Spikes per channel in frames [from_ts, from_ts + n_frames), as int64 (64,). Blocks until those frames
        exist (in accelerated time: makes the simulator produce them, through any gap)."""
        neurons = self._require_open()
        if n_frames <= 0:
            raise DeviceError(f"n_frames must be > 0, got {n_frames!r}")
        self.flush()  # accelerated time: the window's plans, before the producer makes its frames
        if self.before_read is not None:  # the neural record keeps up with the producer (neural_record.pace)
            self.before_read(int(from_ts) - self.readout_lag + int(n_frames))
        self.reading_since = time.monotonic()
        try:
            result = neurons.read(int(n_frames), int(from_ts) - self.readout_lag, analysis=True)
        finally:
            self.reading_since = None
        channels = [s.channel for s in result.spikes]
        self.last_stims = [(int(s.timestamp), int(s.channel)) for s in result.stims]
        if not channels:
            return np.zeros(CHANNEL_COUNT, dtype=np.int64)
        return np.bincount(np.asarray(channels, dtype=np.int64), minlength=CHANNEL_COUNT)[:CHANNEL_COUNT]


    def read_windows(self, starts: Sequence[int], n_frames: int = FRAMES_PER_WINDOW) -> np.ndarray:
        """REALTIME: the spike counts of consecutive windows [s, s + n_frames) for each start s (each start
        n_frames after the one before), in one SDK read, as int64 (len(starts), 64). Unlike read_spike_counts
        the windows are the device's frames as given (no readout lag): the tiler lays them. Blocks until the
        last frame exists. Every read is entered in `read_account`."""
        neurons = self._require_open()
        starts = [int(s) for s in starts]
        if not starts or n_frames <= 0:
            raise DeviceError(f"read_windows needs windows and n_frames > 0, got {len(starts)}, {n_frames!r}")
        if any(b - a != n_frames for a, b in zip(starts, starts[1:])):
            raise DeviceError("read_windows needs consecutive windows")
        total = len(starts) * int(n_frames)
        self.reading_since = time.monotonic()
        try:
            result = neurons.read(total, starts[0], analysis=True)
        finally:
            self.reading_since = None
        self.read_account.add(starts[0], starts[0] + total)
        for stim in result.stims:
            self.landing.seen(int(stim.timestamp), int(stim.channel))
        self.landing.read_up_to(starts[0] + total - self.frames_per_window)  # a window's grace: plans still pending
        counts = np.zeros((len(starts), CHANNEL_COUNT), dtype=np.int64)
        if result.spikes:
            at = np.fromiter((int(s.timestamp) for s in result.spikes), dtype=np.int64, count=len(result.spikes))
            ch = np.fromiter((int(s.channel) for s in result.spikes), dtype=np.int64, count=len(result.spikes))
            k = (at - starts[0]) // int(n_frames)
            inside = (k >= 0) & (k < len(starts)) & (ch >= 0) & (ch < CHANNEL_COUNT)
            np.add.at(counts, (k[inside], ch[inside]), 1)
        return counts


def _sdk_version() -> str:
    try:
        from importlib.metadata import version

        return version("cl-sdk")
    except Exception:  # a CL1's own cl package may not be cl-sdk's distribution
        return "unknown"


def _plain(value):
    """JSON-safe copy of the system attributes (nested dicts of str/int/float/bool; anything else as str)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value if isinstance(value, (str, int, float, bool)) or value is None else str(value)


def _try_import_cl():
    try:
        import cl  # noqa: PLC0415 (lazy on purpose: cl-sdk needs Python >= 3.12 and is an optional extra)
    except ImportError:
        return None
    return cl
