"""Write a session as one NWB file (Neurodata Without Borders, read by pynwb, NWB Widgets, DANDI), from its log
alone: the electrode table, the stimulation, the rallies, hits and misses, the ball and paddle, the agent's
diagnostics and, for a CL session, the spike counts and delivered pulses (docs/nwb.md).

Needs the optional extra: pip install 'dishbrain-rig[nwb]'. A missing, corrupt or non-MCAP SESSION is refused
with one line, exit 1.
"""
from __future__ import annotations

from pathlib import Path

from rig.commands import options

SUMMARY = "write a session as NWB (pynwb), from its log"
SYNOPSIS = "SESSION [--out FILE.nwb]"
COMMAND = "export-nwb"


def add_arguments(parser) -> None:
    parser.add_argument("mcap", type=Path, metavar="SESSION",
                        help="a session folder written by `rig run` (a rosbag2 bag), or its session.mcap")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE.nwb",
                        help="the NWB file to write (default: <log stem>.nwb beside the log, e.g. session.nwb)")


def fail(text: str):
    options.fail(COMMAND, text)


def run(args) -> int:
    path = options.log_file(COMMAND, args.mcap)
    try:
        import pynwb  # noqa: F401 - the optional extra
    except ImportError:
        fail("pynwb is not installed: pip install 'dishbrain-rig[nwb]' (or pynwb)")
    from recorder.analysis import read_session_log
    from recorder.mcap_io import LogFileError
    from recorder.nwb import SessionFacts, build_nwb, file_sha256, write_nwb
    from recorder.timeline import read_timeline
    from rig_interfaces.contract import EventName

    try:
        log = read_session_log(str(path))
        tick_s = float((log.config or {}).get("tick_s", 0.06))
        timeline = read_timeline(str(path), tick_s)
    except LogFileError as exc:
        fail(f"cannot read {exc}")
    except Exception as exc:  # events that do not make a session (LogError), an unreadable file
        fail(f"cannot read {path} as a rig MCAP log: {' '.join(str(exc).split())}")
    if log.check.kind == "truncated":
        options.warn(COMMAND, f"{path}: {log.check.reason}; exporting what it holds")
    layout = session_layout(log.config)
    out = args.out or path.with_suffix(".nwb")
    facts = SessionFacts(config=log.config or {}, session_id=session_id(path), file_sha256=file_sha256(str(path)),
                         source=f"dishbrain-rig {package_version()} (rig export-nwb)")
    record = neural_record_of(path) if layout is not None else None
    nwb = build_nwb(timeline, log.episodes, facts, layout, record)
    try:
        write_nwb(nwb, str(out))
    except OSError as exc:
        fail(f"cannot write {out}: {exc.strerror or exc}")
    print(f"nwb: {out}")
    print(f"  {len(log.episodes)} rallies, {len(timeline.events_named(EventName.HIT))} hits, "
          f"{len(timeline.events_named(EventName.MISS))} misses, {len(timeline.frame_s)} stimulation frames, "
          f"{len(timeline.state_s)} states, {len(timeline.command_s)} commands"
          + (f", {len(timeline.spike_window_s)} spike-count windows, {len(timeline.pulses)} delivered pulses"
             if layout is not None else ""))
    if record is not None:
        print(f"  units: {len(set(record.spikes.channels.tolist()))} channels, {len(record.spikes.times_s)} spike "
              f"times from the neural record {Path(record.path).name}")
    if timeline.skipped:
        print("  skipped (break the contract): " + ", ".join(f"{t} {n}" for t, n in sorted(timeline.skipped.items())))
    return 0


def neural_record_of(path: Path):
    """The CL session's neural record beside its log (spike times for the Units), or None: none there, or one
    that cannot be read (one warning line: the file is written without Units)."""
    from recorder.neural_record import NeuralRecordError, find_neural_record, read_neural_record

    found = find_neural_record(path.parent)
    if found is None:
        return None
    try:
        record = read_neural_record(found)
    except NeuralRecordError as exc:
        options.warn(COMMAND, f"no Units: {exc}")
        return None
    if not record.rig_time:
        options.warn(COMMAND, f"no Units: {found.name} has no rig events to place its spikes in the session's time")
        return None
    return record


def session_id(path: Path) -> str:
    """The run folder's name for a session.mcap (runs/<time>-<agent>-s<seed>), else the file's stem."""
    return (path.parent.name if path.name == "session.mcap" and path.parent.name else path.stem).replace("/", "-")


def session_layout(config):
    """The CL bridge's electrode layout for a CL session (its `layout` setting, else the default), else None."""
    from cl_bridge.layout import LayoutError, load_layout
    from rig_interfaces.config import CL_AGENT

    if (config or {}).get("agent") != CL_AGENT:
        return None
    params = config.get("agent_params") or {}
    try:
        return load_layout((params.get("layout") or None) if isinstance(params, dict) else None)
    except LayoutError as exc:
        fail(f"the session's CL layout cannot be read: {exc}")


def package_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("dishbrain-rig")
    except metadata.PackageNotFoundError:
        return "(not installed)"
