"""A session's log -> one NWB file (pynwb, the optional extra `nwb`; docs/nwb.md says where each thing goes).

    electrodes         the emulated rig's 16 electrodes (s0..s7 sensory, p0..p7 proprioceptive); for a CL session
                       the MEA's 64 channels instead, each with the rig electrode or motor region it serves
    stimulus           the sensory frames' rate, amplitude and pulse width on the 16 electrodes (TimeSeries), and
                       every frame, feedback included, as an interval with the same values
                       (intervals/stimulation_frames); a CL session's delivered pulses as intervals
                       (intervals/delivered_pulses)
    trials             the rallies (serve to miss): hits, ace, long
    intervals          hits and misses, each the tick it happened in
    processing/behavior  the ball and the paddle (Position: SpatialSeries in pixels), their velocities and the
                       paddle commands (BehavioralTimeSeries)
    processing/misc    the agent's diagnostics, one series per key
    processing/ecephys a CL session's spike counts per channel and frame window
    units              a CL session's spike times per MEA channel, from its neural record where it exists

Time is the rig's simulated time (tick k at k x tick_s), from session_start_time = the wall clock of the log's
first message. The log holds spike *counts* per 60 ms window, not spike times: the counts go to a TimeSeries,
one column per channel; the spike times come from the CL session's neural record, where it exists (Units).

There is no Subject: an in-silico session has no animal (nwbinspector's subject checks do not apply).
"""
from __future__ import annotations

import hashlib
import json
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Dict, Optional

import numpy as np

from pong_game_node.game import FIELD_HEIGHT, FIELD_WIDTH, Episode
from recorder.timeline import BALL_FIELDS, BALL_VELOCITY_FIELDS, Timeline
from rig_interfaces import contract as c

KAGAN_2022_DOI = "doi:10.1016/j.neuron.2022.09.001"
IN_SILICO = "in silico (the rig emulated by dishbrain-rig; no tissue)"
CL_LOCATION = "neuronal culture on a Cortical Labs MEA (cl-sdk's simulator or a CL1)"
# the frames of the stimulus series: one per rally tick (an empty 'none' frame is a rally tick without input)
SENSORY_KINDS = (c.FrameKind.SENSORY.value, c.FrameKind.NONE.value)
# (quantity, Timeline attribute, SI unit, conversion of the stored values to it)
STIMULUS_QUANTITIES = (("rate", "frame_rate_hz", "Hz", 1.0), ("amplitude", "frame_amplitude_mv", "volts", 1e-3),
                       ("pulse_width", "frame_pulse_width_us", "seconds", 1e-6))
STIMULUS_UNITS = {"rate": "Hz", "amplitude": "mV", "pulse_width": "us per phase"}
# the regular-rate test of the state series: a gap or a repeated stamp means timestamps, not a rate
REGULAR_TOLERANCE = 1e-9


@dataclass(frozen=True)
class SessionFacts:
    """What the NWB file says about the session besides its streams: the configuration and the file's name."""

    config: Dict[str, object]
    session_id: str
    file_sha256: str
    source: str  # e.g. "dishbrain-rig 0.1.0 (rig export-nwb)"


def file_sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def session_identifier(facts: SessionFacts) -> str:
    """The same log always gives the same identifier (a UUID named by the log's bytes)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"dishbrain-rig:session.mcap:{facts.file_sha256}"))


def session_start_time(timeline: Timeline) -> datetime:
    return datetime.fromtimestamp(timeline.first_log_time_ns / 1e9, tz=timezone.utc)


def is_regular(times: np.ndarray, period_s: float) -> bool:
    """Whether samples fall on every period (a series then stores a start and a rate, not each time)."""
    return len(times) > 1 and bool(np.all(np.abs(np.diff(times) - period_s) < REGULAR_TOLERANCE))


def session_description(cfg: Dict[str, object], episodes) -> str:
    return (f"DishBrain Pong played in the emulated rig: agent={cfg.get('agent', '?')} seed={cfg.get('seed', '?')} "
            f"condition={cfg.get('condition', '?')}, {len(episodes)} rallies")


def build_nwb(timeline: Timeline, episodes, facts: SessionFacts, layout=None, record=None):
    """The NWBFile of one session; `layout` (cl_bridge.layout.ElectrodeLayout) for a CL session, else None;
    `record` (recorder.neural_record.NeuralRecord) its neural record where it exists: the Units."""
    from pynwb import NWBFile

    cfg = facts.config
    nwb = NWBFile(
        session_description=session_description(cfg, episodes),
        identifier=session_identifier(facts),
        session_start_time=session_start_time(timeline),
        session_id=facts.session_id,
        experiment_description=("The closed-loop DishBrain rig (Kagan et al. 2022) as a ROS 2 node graph: a Pong "
                                "game, the rig's place / rate stimulation code and feedback, and a player (an "
                                "active-inference agent, a random control, or a neuron bridge)."),
        keywords=["DishBrain", "Pong", "closed loop", "stimulation", "in silico"],
        related_publications=[KAGAN_2022_DOI],
        source_script=facts.source,
        source_script_file_name="rig/commands/export_nwb.py",
        data_collection=("Recorded by the rig's MCAP recorder (every topic, as rosbag2 writes MCAP); times are the "
                         f"rig's simulated time, one engine tick = {timeline.tick_s:g} s. Log sha256 "
                         f"{facts.file_sha256}."),
        stimulus_notes=("Frames of the rig's stimulation code: one sensory frame per rally tick (place code of ball "
                        "y on s0..s7 at a 4-41 Hz rate code of ball x, the paddle's place on p0..p7), the "
                        "predictable hit feedback, and one frame per pulse of the unpredictable miss feedback."),
        notes="session configuration: " + json.dumps(cfg, sort_keys=True, default=str),
    )
    rows = add_electrodes(nwb, layout)
    add_stimulation(nwb, timeline)
    if layout is not None and timeline.pulses:
        add_delivered_pulses(nwb, timeline, rows)
    add_rallies(nwb, episodes)
    for name, what in ((c.EventName.HIT.value, "the paddle returned the ball"),
                       (c.EventName.MISS.value, "the ball passed the paddle")):
        add_game_events(nwb, timeline, name, what)
    add_behaviour(nwb, timeline)
    add_agent_diagnostics(nwb, timeline)
    if timeline.spike_window_s.size:
        add_spike_counts(nwb, timeline, layout)
    if layout is not None and record is not None:
        add_units(nwb, record, rows)
    return nwb


def add_units(nwb, record, rows: Dict[int, int]) -> int:
    """The neural record's spike times as Units: one unit per MEA channel that spiked (multi-unit threshold
    crossings as the device detected them, not sorted neurons), on the session's time axis, observed over the
    part of the record at or after time 0. -> spikes left out for falling before the session's time 0."""
    times, channels = record.spikes
    start, end = max(0.0, record.span_s[0]), record.span_s[1]
    keep = times >= 0.0
    from pynwb.misc import Units

    nwb.units = Units(name="units", resolution=1.0 / record.frames_per_second, description=(
        f"spike times from the CL device's own recording (the neural record, {record.path.rsplit('/', 1)[-1]}): "
        "one unit per MEA channel that spiked, multi-unit threshold crossings as the device detected them, not "
        "sorted neurons"))
    nwb.add_unit_column("channel", "the CL channel (column x 8 + row) whose threshold crossings the unit holds")
    for ch in np.unique(channels[keep]):
        mine = np.sort(times[keep & (channels == ch)])
        nwb.add_unit(spike_times=mine, electrodes=[rows[int(ch)]], channel=int(ch),
                     obs_intervals=[[start, max(end, float(mine[-1]))]])
    return int((~keep).sum())


# ------------------------------------------------------------------------------------------------ electrodes
def add_electrodes(nwb, layout) -> Dict[int, int]:
    """The electrode table; returns CL channel -> row (empty for the emulated rig)."""
    nwb.add_electrode_column("rig_electrode", "the rig electrode (s0..s7 sensory, p0..p7 proprioceptive) the row "
                                              "stands for, or '' for a channel that serves none")
    nwb.add_electrode_column("role", "sensory_electrode, proprioceptive_electrode, motor up, motor down, ground, "
                                     "reference or unused")
    nwb.add_electrode_column("field_y_px", "the centre of the field's y bin the electrode's place code stands for "
                                           "(px, 0 = bottom); NaN for a channel that codes no place")
    if layout is None:
        return _rig_electrodes(nwb)
    return _cl_channels(nwb, layout)


def place_bin_centre_px(electrode: str) -> float:
    """s_i and p_i both code y bin i of the field's height (stim_encoder: 8 bins, s0 / p0 at the bottom)."""
    n = sum(1 for e in c.ELECTRODES if e[0] == electrode[0])
    return (int(electrode[1:]) + 0.5) * FIELD_HEIGHT / n


# an electrode's role by the first letter of its name (stim_encoder.encoding.ELECTRODES: s0..s7, p0..p7)
ELECTRODE_ROLES = {"s": "sensory_electrode", "p": "proprioceptive_electrode"}


def electrode_role(electrode: str) -> str:
    return ELECTRODE_ROLES[electrode[0]]


def _rig_electrodes(nwb) -> Dict[int, int]:
    device = nwb.create_device(name="emulated_rig", description=(
        "The DishBrain rig's stimulation electrodes as dishbrain-rig emulates them: 8 sensory electrodes spread "
        "along the field's height and 8 proprioceptive ones for the paddle's place"))
    groups = {role: nwb.create_electrode_group(name=role, description=f"the rig's {role.replace('_', ' ')}s",
                                               location=IN_SILICO, device=device)
              for role in ELECTRODE_ROLES.values()}
    for e in c.ELECTRODES:
        nwb.add_electrode(group=groups[electrode_role(e)], location=IN_SILICO, rig_electrode=e,
                          role=electrode_role(e), field_y_px=place_bin_centre_px(e))
    return {}


def channel_roles(layout) -> Dict[int, tuple]:
    """CL channel -> (role, rig electrode or '') for all 64 channels of the MEA."""
    from cl_bridge.hardware import GROUND_CHANNELS, REFERENCE_CHANNEL

    roles = {ch: ("unused", "") for ch in range(c.CL_CHANNEL_COUNT)}
    roles.update({ch: ("ground", "") for ch in GROUND_CHANNELS})
    roles[REFERENCE_CHANNEL] = ("reference", "")
    for e, channels in layout.electrodes.items():
        roles.update({ch: (electrode_role(e), e) for ch in channels})
    for region, channels in layout.motor.items():
        roles.update({ch: (f"motor {region}", "") for ch in channels})
    return roles


def _cl_channels(nwb, layout) -> Dict[int, int]:
    from cl_bridge.hardware import GRID_SIDE

    device = nwb.create_device(name="cl_mea", description=(
        "Cortical Labs' 8 x 8 MEA (channel = column x 8 + row) through the CL API; rel_x / rel_y are the grid "
        "column and row (the electrode pitch is not in the log)"))
    roles = channel_roles(layout)
    groups = {}
    for ch in range(c.CL_CHANNEL_COUNT):
        role, electrode = roles[ch]
        if role not in groups:
            groups[role] = nwb.create_electrode_group(name=role.replace(" ", "_"), description=f"{role} channels "
                                                      "of the CL bridge's layout", location=CL_LOCATION,
                                                      device=device)
        nwb.add_electrode(group=groups[role], location=CL_LOCATION, rel_x=float(ch // GRID_SIDE),
                          rel_y=float(ch % GRID_SIDE), rig_electrode=electrode, role=role,
                          field_y_px=place_bin_centre_px(electrode) if electrode else float("nan"))
    return {ch: ch for ch in range(c.CL_CHANNEL_COUNT)}


# ------------------------------------------------------------------------------------------------ stimulation
def add_stimulation(nwb, timeline: Timeline) -> None:
    """The sensory frames as three stimulus series (rate, amplitude, pulse width of the 16 electrodes; one sensory
    frame per rally tick), and every frame, feedback included, as an interval with the same 16 values."""
    from pynwb import TimeSeries
    from pynwb.epoch import TimeIntervals

    if not len(timeline.frame_s):
        return
    kinds = np.array(timeline.frame_kind, dtype=object)
    sensory = np.isin(kinds, SENSORY_KINDS)
    columns = ", ".join(c.ELECTRODES)
    for quantity, data, unit, conversion in STIMULUS_QUANTITIES:
        values = getattr(timeline, data)
        if sensory.any():
            nwb.add_stimulus(TimeSeries(
                name=f"sensory_stimulation_{quantity}", data=values[sensory], unit=unit, conversion=conversion,
                **timing(timeline.frame_s[sensory], timeline.tick_s),
                description=(f"{quantity.replace('_', ' ')} of each electrode in every sensory frame, one per rally "
                             f"tick (columns {columns}; 0 = not stimulated); the feedback frames are in "
                             "intervals/stimulation_frames"),
            ))
    frames = TimeIntervals(name="stimulation_frames", description=(
        "every stimulation frame the encoder sent, over the tick it is delivered in"))
    frames.add_column("kind", "sensory, none (a rally tick without input), predictable (hit feedback) or "
                              "unpredictable (one pulse of the miss feedback)")
    for quantity, data, unit, conversion in STIMULUS_QUANTITIES:
        frames.add_column(data[len("frame_"):], f"{quantity.replace('_', ' ')} of each electrode ({columns}), in "
                                                f"{STIMULUS_UNITS[quantity]}")
    for i, (t, kind) in enumerate(zip(timeline.frame_s, timeline.frame_kind)):
        frames.add_row(start_time=float(t), stop_time=float(t) + timeline.tick_s, kind=kind,
                       **{data[len("frame_"):]: getattr(timeline, data)[i].tolist()
                          for _, data, _, _ in STIMULUS_QUANTITIES})
    nwb.add_time_intervals(frames)


def add_delivered_pulses(nwb, timeline: Timeline, rows: Dict[int, int]) -> None:
    """A CL session's pulses as the bridge delivered them (biphasic: two phases of phase_us each)."""
    from pynwb.epoch import TimeIntervals

    pulses = TimeIntervals(name="delivered_pulses", description="every biphasic pulse the CL bridge delivered")
    pulses.add_column("channel", "CL channel (column x 8 + row)")
    pulses.add_column("current_ua", "current of the first (cathodic) phase, uA; the second phase mirrors it")
    pulses.add_column("phase_us", "width of each phase, us")
    pulses.add_column("kind", "the kind of the frame it delivered")
    for p in sorted(timeline.pulses, key=lambda p: (p.onset_s, p.pulse.channel)):
        start = p.onset_s
        pulses.add_row(start_time=start, stop_time=start + 2 * p.pulse.phase_us * 1e-6,
                       channel=int(p.pulse.channel), current_ua=float(p.pulse.current_ua),
                       phase_us=float(p.pulse.phase_us), kind=p.kind)
    nwb.add_time_intervals(pulses)


# ------------------------------------------------------------------------------------------------ the game
def add_rallies(nwb, episodes) -> None:
    """The rallies as the file's trials: from the serve to the miss."""
    if not episodes:
        return
    nwb.add_trial_column("hits", "times the paddle returned the ball in this rally")
    nwb.add_trial_column("ace", "no hit: the first ball of the serve was missed")
    nwb.add_trial_column("long", "3 hits or more (the paper's long rally)")
    nwb.add_trial_column("start_tick", "the engine tick of the serve")
    nwb.add_trial_column("end_tick", "the engine tick of the miss")
    for e in episodes:
        e: Episode
        nwb.add_trial(start_time=float(e.start_s), stop_time=float(e.end_s), hits=int(e.hits), ace=bool(e.ace),
                      long=bool(e.long), start_tick=int(e.start_tick), end_tick=int(e.end_tick))


def add_game_events(nwb, timeline: Timeline, name: str, what: str) -> None:
    """Every hit (or miss) as the tick it happened in, with the game's counters at that moment."""
    from pynwb.epoch import TimeIntervals

    events = timeline.events_named(name)
    if not events:
        return
    table = TimeIntervals(name=f"{name}es" if name.endswith("s") else f"{name}s",
                          description=f"each {name} ({what}), over the engine tick it happened in")
    for field_name, text in (("rally", "the rally's number, from 0"), ("rally_hits", "hits in the rally so far"),
                             ("total_hits", "hits in the session so far")):
        table.add_column(field_name, text)
    for values, t in events:
        table.add_row(start_time=t, stop_time=t + timeline.tick_s, rally=int(values["rally"]),
                      rally_hits=int(values["rally_hits"]), total_hits=int(values["total_hits"]))
    nwb.add_time_intervals(table)


def timing(times: np.ndarray, period_s: float) -> dict:
    """A series on every tick stores its start and rate; any other its timestamps."""
    if is_regular(times, period_s):
        return {"starting_time": float(times[0]), "rate": 1.0 / period_s}
    return {"timestamps": times}


def add_behaviour(nwb, timeline: Timeline) -> None:
    from pynwb import TimeSeries
    from pynwb.behavior import BehavioralTimeSeries, Position, SpatialSeries

    if not timeline.state_s.size and not timeline.command_s.size:
        return
    module = nwb.create_processing_module("behavior", "the game as played: the ball, the paddle, the commands")
    if timeline.state_s.size:
        on_ticks = timing(timeline.state_s, timeline.tick_s)
        frame = (f"the game's field, {FIELD_WIDTH:g} x {FIELD_HEIGHT:g} px: x from the paddle's face (0) to the far "
                 "wall, y from the bottom (0) to the top")
        ball = np.column_stack([timeline.state[f] for f in BALL_FIELDS])
        position = Position(name="Position")
        position.add_spatial_series(SpatialSeries(name="ball", data=ball, reference_frame=frame, unit="pixels",
                                                  description="the ball's x, y at each tick", **on_ticks))
        position.add_spatial_series(SpatialSeries(name="paddle", data=timeline.state["paddle_y"],
                                                  reference_frame=frame, unit="pixels",
                                                  description="the paddle's centre y at each tick", **on_ticks))
        module.add(position)
        velocity = BehavioralTimeSeries(name="velocity")
        per_second = 1.0 / timeline.tick_s  # the engine moves in px per step
        velocity.add_timeseries(TimeSeries(
            name="ball_velocity", data=np.column_stack([timeline.state[f] for f in BALL_VELOCITY_FIELDS]),
            unit="pixels/s", conversion=per_second, description="the ball's vx, vy (data in px per engine step)",
            **on_ticks))
        velocity.add_timeseries(TimeSeries(name="paddle_velocity", data=timeline.state["paddle_v"],
                                           unit="pixels/s", conversion=per_second,
                                           description="the paddle's velocity (data in px per engine step)",
                                           **on_ticks))
        module.add(velocity)
    if timeline.command_s.size:
        commands = BehavioralTimeSeries(name="paddle_commands")
        commands.add_timeseries(TimeSeries(
            name="paddle_command", data=timeline.command, unit="n.a.", **timing(timeline.command_s, timeline.tick_s),
            description=("the player's command per frame answered (twist.linear.y in [-1, 1]: above 1/3 up, below "
                         "-1/3 down, else stay), at the stamp of the frame it answers")))
        module.add(commands)


def add_agent_diagnostics(nwb, timeline: Timeline) -> None:
    from pynwb import TimeSeries
    from pynwb.behavior import BehavioralTimeSeries

    keys = [k for k, v in timeline.diagnostics.items() if np.isfinite(v).any()]  # an all-NaN key says nothing
    if not keys or not timeline.diagnostics_s.size:
        return
    module = nwb.create_processing_module("misc", "what the player reported besides its commands")
    series = BehavioralTimeSeries(name="agent_diagnostics")
    for key in keys:
        series.add_timeseries(TimeSeries(name=key, data=timeline.diagnostics[key], unit="n.a.",
                                         **timing(timeline.diagnostics_s, timeline.tick_s),
                                         description=f"the agent's {key} at the stamp of the frame it answered"))
    module.add(series)


def add_spike_counts(nwb, timeline: Timeline, layout: Optional[object]) -> None:
    from pynwb import TimeSeries

    module = nwb.create_processing_module("ecephys", "the culture's spikes as the CL bridge counted them")
    module.add(TimeSeries(
        name="spike_counts", data=timeline.spike_counts, unit="spikes",
        **timing(timeline.spike_window_s, timeline.tick_s),
        description=("spikes counted on each CL channel (columns ch0..ch63 = rows 0..63 of the electrode table) in "
                     f"the frame's window ({timeline.tick_s:g} s from the stamp); the log holds counts, not spike "
                     "times")))


def write_nwb(nwb, path: str) -> None:
    from pynwb import NWBHDF5IO

    with NWBHDF5IO(path, "w") as io:
        io.write(nwb)
