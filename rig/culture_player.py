"""The CL bridge on an in-silico culture, in this process: what `agent = cl` with `source = culture` does in the
graph (cl_bridge/node.py), minus ROS and cl-sdk, so a culture session runs with `rig run --in-process` and in the
sweeps. The culture sits behind cl_bridge.culture.DirectCultureDevice: no SDK and no device gate in between (the
bridge's own gate still checks every pulse); docs/culture.md says what differs from the real path.
"""
from __future__ import annotations

from typing import Dict, List, Optional

import numpy as np

from cl_bridge.bridge import ClBridge
from cl_bridge.culture import INPUTS, CultureLayout, DirectCultureDevice
from cl_bridge.cultures import input_motor_mapping, make_culture
from cl_bridge.hardware import CHANNEL_COUNT, FRAMES_PER_SECOND
from cl_bridge.network import STEP_FRAMES, NetworkCulture
from cl_bridge.device import device_seeds
from cl_bridge.layout import load_layout
from cl_bridge.settings import CULTURE_SOURCE
from pong_game_node.game import Action
from rig_interfaces.config import SessionConfig, bridge_settings
from rig_interfaces.contract import CMD_THRESHOLD
from rig_interfaces.seeding import session_streams
from stim_encoder.encoding import Frame, SafetyEnvelope

NEEDS_CULTURE = ("in-process, the cl bridge plays only on the culture source (--agent-param source=culture): the "
                 "noise source is cl-sdk's own and needs the graph")


def culture_seed(session_seed: int) -> int:
    """The culture's seed, derived as the bridge node derives its device's (so both paths build one culture)."""
    return device_seeds(int(session_streams(session_seed).agent.integers(2**31 - 1)))[1]


def action_of(motor: float) -> Action:
    """The contract's motor signal -> the paddle's action (the game's reading of /paddle/cmd)."""
    return Action.UP if motor > CMD_THRESHOLD else Action.DOWN if motor < -CMD_THRESHOLD else Action.STAY


MS_PER_S = 1000
CULTURE_WINDOW_S = DirectCultureDevice.frames_per_window / FRAMES_PER_SECOND  # the culture's time per game tick


class ActivityRecord:
    """What the culture did, kept for `rig analyze` (docs/culture.md, "What the culture does, shown"): every spike
    of the model on its own clock (1 ms steps; the network: which neuron, recorded by an electrode or not; the
    projection: which channel), and its input -> motor mapping (cultures.input_motor_mapping) at minute 0, at
    every whole simulated minute, and at the end. Observing changes nothing the culture does."""

    def __init__(self, culture, tick_s: float) -> None:
        self.culture, self.tick_s = culture, float(tick_s)
        self.unit = "neuron" if isinstance(culture, NetworkCulture) else "channel"
        self._ms: List[np.ndarray] = []
        self._units: List[np.ndarray] = []
        self.mapping_minutes: List[float] = []
        self.mappings: List[np.ndarray] = []
        self.snapshot(0.0)
        if isinstance(culture, NetworkCulture):
            culture.on_spikes = self.on_neuron_spikes

    def on_neuron_spikes(self, steps: np.ndarray, neurons: np.ndarray) -> None:
        self._ms.append((steps * (STEP_FRAMES * MS_PER_S // FRAMES_PER_SECOND)).astype(np.uint32))
        self._units.append(neurons.astype(np.int16))

    def on_channel_spikes(self, timestamps: np.ndarray, channels: np.ndarray) -> None:
        self._ms.append((timestamps * MS_PER_S // FRAMES_PER_SECOND).astype(np.uint32))
        self._units.append(channels.astype(np.int16))

    def snapshot(self, minute: float) -> None:
        self.mapping_minutes.append(float(minute))
        self.mappings.append(input_motor_mapping(self.culture))

    def on_tick(self, tick: int) -> None:
        """A snapshot of the mapping at each whole simulated minute the session passes."""
        if int(tick * self.tick_s // 60) > int(self.mapping_minutes[-1]):
            self.snapshot(float(int(tick * self.tick_s // 60)))

    def finish(self, minute: float) -> None:
        """The last snapshot, at the session's end (replacing one taken at that same minute)."""
        if self.mapping_minutes and self.mapping_minutes[-1] >= minute:
            self.mapping_minutes.pop(), self.mappings.pop()
        self.snapshot(minute)

    def spikes(self):
        """(times in ms on the culture's clock, unit index), in time order."""
        if not self._ms:
            return np.zeros(0, np.uint32), np.zeros(0, np.int16)
        ms, units = np.concatenate(self._ms), np.concatenate(self._units)
        order = np.argsort(ms, kind="stable")
        return ms[order], units[order]

    def arrays(self) -> Dict[str, np.ndarray]:
        """What spikes.npz holds (recorder.culture_activity.load_activity reads it)."""
        ms, units = self.spikes()
        if self.unit == "neuron":
            channel_of, n_excitatory = self.culture.channel_of.astype(np.int16), self.culture.n_e
        else:
            channel_of, n_excitatory = np.arange(CHANNEL_COUNT, dtype=np.int16), CHANNEL_COUNT
        return {"times_ms": ms, "units": units, "unit": np.array(self.unit), "channel_of": channel_of,
                "n_excitatory": np.array(n_excitatory), "culture_window_s": np.array(CULTURE_WINDOW_S),
                "tick_s": np.array(self.tick_s)}

    def mapping(self) -> Dict[str, object]:
        """What culture_mapping.json holds: the snapshots, inputs x (up, down)."""
        return {"model": "network" if self.unit == "neuron" else "projection", "inputs": list(INPUTS),
                "regions": ["up", "down"], "minutes": self.mapping_minutes,
                "drive": [np.round(m, 6).tolist() for m in self.mappings]}


class RecordedDirectDevice(DirectCultureDevice):
    """DirectCultureDevice that also hands the channels' spikes to an ActivityRecord (the projection model has no
    neurons to observe)."""

    record: Optional[ActivityRecord] = None

    def read_spike_counts(self, from_ts: int, n_frames: int) -> np.ndarray:
        ts, ch = self.culture.spikes(from_ts, n_frames)
        if self.record is not None:
            self.record.on_channel_spikes(ts, ch)
        return np.bincount(ch, minlength=CHANNEL_COUNT).astype(np.int64)


class CulturePlayer:
    """Plays a session's frames through the bridge onto the culture; `.agent` is itself (the loop logs its
    diagnostics). With `record`, `.record` keeps the culture's spikes and mapping (ActivityRecord)."""

    def __init__(self, cfg: SessionConfig, record: bool = False) -> None:
        settings = bridge_settings(cfg)
        if settings.source != CULTURE_SOURCE:
            raise ValueError(NEEDS_CULTURE)
        layout = load_layout(settings.layout or None)
        self.culture = make_culture(CultureLayout.of(layout), culture_seed(cfg.seed), {}, settings.plasticity,
                                    settings.culture_model)
        self.device = RecordedDirectDevice(self.culture)
        self.bridge = ClBridge(settings, layout, self.device)
        self.agent = self
        self._motor = 0.0
        self._window_spikes = 0
        self.record = ActivityRecord(self.culture, cfg.tick_s) if record else None
        if self.record is not None and self.record.unit == "channel":
            self.device.record = self.record

    def on_frame(self, frame: Frame, checked_by: Optional[SafetyEnvelope] = None) -> Optional[Action]:
        if self.record is not None:
            self.record.on_tick(frame.tick)
        step = self.bridge.on_frame(frame, self.device.window_start(frame.tick))
        if step.spike_counts is not None:
            self._window_spikes = int(step.spike_counts.sum())
        if step.motor is None:
            return None
        self._motor = step.motor
        return action_of(step.motor)

    def diagnostics(self) -> Dict[str, float]:
        return {"motor_signal": float(self._motor), "window_spikes": float(self._window_spikes)}
