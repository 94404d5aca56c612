"""cl-sdk data source around the responsive culture (cl_bridge/culture.py), and its factory.

Registered by ClDevice as
    cl.sim.set_simulator_data_source("cl_bridge.culture_source:make_source", config={...})
config (JSON): {"seed": int, "layout": {"electrodes": {...}, "motor": {...}} (default: the bridge's default
layout), "plasticity": bool, "params": {the model's parameter: value}, "model": "projection" | "network"}
(cl_bridge/cultures.py).

The simulator's producer (a subprocess) calls on_stims() with every committed pulse before it asks read() for the
frames that contain it, and reads in order: exactly what Culture needs. Frames are returned as None (the
simulator fills zeros): the bridge reads spikes, and a flat trace costs nothing to produce.

Spikes carry no waveform. They are handed to the producer as the SDK's own shared-memory records (SpikeRecord),
all sharing one read-only zero snippet of the SDK's length (SPIKE_SAMPLES_TOTAL, 75 samples in cl-sdk 1.0.0),
with the mean given (0.0). The producer accepts such records as they are; a DataSourceSpike with samples=None
(the documented "no waveform available") would make it build a zero snippet and a record per spike: ~80 us
more for a projection window's ~36 spikes, on the serial path of every LOCKSTEP tick
(bench/bench_culture_source.py). Both names are private to cl-sdk (pinned <1.1): if they are missing the source
falls back to DataSourceSpike, which gives the same spikes.
"""
from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence

import numpy as np

from cl.sim import DataSourceBatch, DataSourceSpike, DataSourceStim, SimulatorDataSource, SimulatorDataSourceMetadata

from cl_bridge.culture import CHANNEL_COUNT, CultureLayout
from cl_bridge.cultures import DEFAULT_MODEL, make_culture
from cl_bridge.sim_waits import install_simulator_waits

try:  # cl-sdk's shared-memory spike record and its waveform length (private to the SDK: see the docstring)
    from cl._sim._data_buffer import SPIKE_SAMPLES_TOTAL, SpikeRecord
except ImportError:  # another cl-sdk: the public type, converted by the producer
    SpikeRecord, SPIKE_SAMPLES_TOTAL = None, 0

# this module is imported by the simulator's producer process: its wait for the next read sleeps rather than
# spins (cl_bridge.sim_waits), so that an idle producer leaves the graph's nodes their CPU
install_simulator_waits(("cl._sim._data_producer",))

__all__ = ["CultureSource", "make_source", "spike_list"]


def _no_waveform():
    """The one zero snippet every spike shares: read-only, so no spike's samples can be changed through another."""
    zeros = np.zeros(SPIKE_SAMPLES_TOTAL, dtype=np.float32)
    zeros.flags.writeable = False
    return zeros


_NO_WAVEFORM = _no_waveform() if SpikeRecord is not None else None


def spike_list(timestamps: Sequence[int], channels: Sequence[int]) -> list:
    """The producer's spikes for these (frame, channel) pairs: SpikeRecords where the SDK has them, else
    DataSourceSpikes with no waveform."""
    if SpikeRecord is not None:
        return [SpikeRecord(timestamp=t, channel=c, channel_mean_sample=0.0, samples=_NO_WAVEFORM)
                for t, c in zip(timestamps, channels)]
    return [DataSourceSpike(timestamp=t, channel=c, samples=None, channel_mean_sample=0.0)
            for t, c in zip(timestamps, channels)]


class CultureSource(SimulatorDataSource):
    def __init__(self, seed: int = 0, layout: Optional[Mapping[str, Any]] = None, plasticity: bool = False,
                 params: Optional[Mapping[str, Any]] = None, model: str = DEFAULT_MODEL) -> None:
        # validate in the parent process too, so a bad config fails with its message before the subprocess starts
        self._layout = CultureLayout.from_dict(layout) if layout is not None else CultureLayout.default()
        self._seed, self._plasticity, self._model = int(seed), bool(plasticity), model
        self._params = dict(params or {})
        make_culture(self._layout, self._seed, self._params, self._plasticity, self._model)
        self._metadata = SimulatorDataSourceMetadata(channel_count=CHANNEL_COUNT)
        self.culture: Optional[object] = None  # the model cl_bridge.cultures.make_culture built

    @property
    def metadata(self) -> SimulatorDataSourceMetadata:
        return self._metadata

    def open(self) -> None:
        self.culture = make_culture(self._layout, self._seed, self._params, self._plasticity, self._model)

    def close(self) -> None:
        self.culture = None

    def on_stims(self, stims: Sequence[DataSourceStim]) -> None:
        culture = self.culture
        if culture is None:
            return
        for stim in sorted(stims, key=lambda s: (s.timestamp, s.channel)):
            culture.stimulate(stim.timestamp, stim.channel, stim.phase_durations_us, stim.phase_currents_uA)

    def on_stim(self, stim: DataSourceStim) -> None:
        self.on_stims((stim,))

    def read(self, from_timestamp: int, frame_count: int) -> DataSourceBatch:
        if self.culture is None:
            self.open()
        ts, ch = self.culture.spikes(from_timestamp, frame_count)
        if ts.size == 0:
            return DataSourceBatch(frames=None)
        return DataSourceBatch(frames=None, spikes=spike_list(ts.tolist(), ch.tolist()))


def make_source(seed: int = 0, layout: Optional[Mapping[str, Any]] = None, plasticity: bool = False,
                params: Optional[Mapping[str, Any]] = None, model: str = DEFAULT_MODEL) -> CultureSource:
    """The factory cl-sdk calls (with the config as keyword arguments) in the parent and in the producer."""
    return CultureSource(seed=seed, layout=layout, plasticity=plasticity, params=params, model=model)
