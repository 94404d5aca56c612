"""Read session.mcap alone (finished or cut off), rebuild the per-rally episode table and report the game metrics
of minutes 0-5 and 5-20. The figures go beside the log, named as `rig run` names them (rally_length.png,
agent_diagnostics.png; <stem>_rally_length.png ... for a log not called session.mcap).

A complete or truncated log (a one-line warning for the latter) is analysed, exit 0; a missing, corrupt, empty
or non-MCAP file is refused with a one-line error, exit 1 (nothing of a damaged log is reported).

An in-process session's folder (episodes.csv and metrics.json, no MCAP) is analysed from its table. Where the
folder holds a culture's record (spikes.npz, culture_mapping.json: `rig run --in-process --agent cl` on the
culture), the culture's figures go beside the others: culture_activity.png (raster, array-wide rate and network
bursts, bursts per minute, rallies) and culture_mapping.png (input -> motor mapping at minute 0, at the end, the
change); recorder/culture_activity.py.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

from rig.commands import options

SUMMARY = "rebuild the episode table and metrics from a session's MCAP"
SYNOPSIS = "session.mcap|FOLDER [--timing paper] [--aggregation per-minute-mean] [--plot out.png] [--json]"
IN_PROCESS_FILES = ("episodes.csv", "metrics.json")  # what an in-process session's folder holds (rig/session.py)


def add_arguments(parser) -> None:
    options.add_log_argument(parser, "a session.mcap written by `rig run`, or its folder (a rosbag2 bag), or the "
                                     "folder of an in-process session (episodes.csv, metrics.json)")
    options.add_timing_arguments(parser, "simulated", elsewhere="`rig report` defaults to paper; the first line of "
                                                                 "the output names the timing")
    parser.add_argument("--plot", type=Path, default=None,
                        help="PNG of rally length over time (default beside the log; the agent's diagnostics go "
                             "beside it, as <stem>_agent_diagnostics.png)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")


def read_log(path: Path):
    """The session log of `path`, or one line and exit 1 for a file that is none."""
    from recorder.analysis import read_session_log
    from recorder.mcap_io import LogFileError

    try:
        log = read_session_log(str(path))
    except LogFileError as exc:
        options.fail("analyze", f"cannot read {exc}")
    except Exception as exc:  # e.g. events that do not make a session (LogError), an unreadable file
        options.fail("analyze", f"cannot read {path} as a rig MCAP log: {' '.join(str(exc).split())}")
    if log.check.kind == "truncated":
        options.warn("analyze", f"{path}: {log.check.reason}")
    return log


def in_process_folder(path: Path) -> bool:
    """A folder `rig run --in-process` wrote: its table and report, and no MCAP."""
    path = Path(path)
    return (path.is_dir() and not any(path.glob("*.mcap"))
            and all((path / name).is_file() for name in IN_PROCESS_FILES))


def run(args) -> int:
    from recorder.analysis import format_metrics
    from recorder.mcap_io import skipped_text
    from recorder.plots import figure_paths, plot_agent_diagnostics, plot_rally_lengths, session_title
    from rig.session import hits_text

    if in_process_folder(args.mcap):
        return run_in_process_folder(args, Path(args.mcap))
    path = options.log_file("analyze", args.mcap)
    log = read_log(path)
    metrics = log.metrics(args.timing, args.aggregation)
    figures = figure_paths(path)
    plot = args.plot or figures.rally_length
    agent_plot = plot.with_name(f"{plot.stem}_agent_diagnostics.png") if args.plot else figures.agent_diagnostics
    title = session_title(log.config, via="from the log", timing=args.timing, fallback=path.name)
    diag_plot = None
    if log.episodes:
        plot_rally_lengths(log.episodes, str(plot), timing=args.timing, title=title)
        diag_plot = plot_agent_diagnostics(log.diagnostics_per_episode, log.episodes, str(agent_plot),
                                           timing=args.timing, title=f"{title}: agent diagnostics")
    neural_plot = record = None
    if log.neural is not None:  # a bridged session: firing rates by region beside the game
        record = read_record_beside(path)  # the CL side's own recording, where it exists: spike times
        neural_plot = plot_neural(log, figures.neural, title, record)
    ticks = (log.end_stats or {}).get("ticks")
    culture = culture_figures(path.parent, log.config, log.episodes, figures, title,
                              ticks * float(log.config.get("tick_s", 0.06)) if ticks else None)
    if args.json:
        print(json.dumps({"metrics": metrics, "message_counts": log.counts, "complete_file": log.complete_file,
                          "file": log.check._asdict(), "undecodable": log.undecodable,
                          "unknown_schema": log.unknown_schema, "game_end_statistics": log.end_stats,
                          **({"culture": culture} if culture else {}),
                          **({"neural_record": record_summary(record)} if record is not None else {})},
                         indent=2, default=str))
        return 0
    print(f"timing: {args.timing}" + (" (the default of `rig analyze`; `rig report` defaults to paper: "
                                      "--timing paper to match it)" if args.timing == "simulated" else
                                      " (as `rig report` by default)"))
    print(f"{path}: {'finished' if log.complete_file else 'CUT OFF (read up to its last chunk)'} file, "
          f"{sum(log.counts.values())} messages")
    skipped = skipped_text(log.undecodable, log.unknown_schema)
    if skipped:
        print(f"skipped: {skipped}")
    game_hits = (log.end_stats or {}).get("total_hits")
    hits = hits_text(metrics["total_hits"], None if game_hits is None else int(game_hits))
    print(f"rallies: {metrics['episodes']}  hits: {hits}  timing: {args.timing}  "
          f"aggregation: {args.aggregation}" + (" (the paper's; not per rally)"
                                                if args.aggregation == "per-minute-mean" else ""))
    print(format_metrics(metrics))
    if log.episodes:
        print(f"plot: {plot}" + (f"\nagent diagnostics (Gamma, NTE of B / C / CL): {diag_plot}" if diag_plot else ""))
    if record is not None:
        r = record_summary(record)
        print(f"neural record: {r['file']}: {r['spikes']} spikes, {r['stims']} stimulations, {r['events']} rig "
              f"events over {r['seconds']:.1f} s" + ("" if record.rig_time else " (no anchors: times from its start)"))
    if neural_plot:
        print(f"neural activity (firing rate by region, {log.neural.pulses_delivered} pulses delivered"
              + (", from the neural record's spike times" if record is not None else ", from /bridge/spikes counts")
              + f"): {neural_plot}")
    print_culture(culture)
    return 0


def run_in_process_folder(args, folder: Path) -> int:
    """`rig analyze FOLDER` of an in-process session: its episode table, metrics and figures (no MCAP to read)."""
    from recorder.analysis import format_metrics
    from recorder.metrics import session_metrics
    from recorder.plots import figure_paths, plot_rally_lengths, session_title
    from rig_interfaces.episode_table import read_episodes_csv

    try:
        report = json.loads((folder / "metrics.json").read_text())
        config = report.get("config") or {}
        episodes = read_episodes_csv(str(folder / "episodes.csv"))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        options.fail("analyze", f"cannot read the in-process session in {folder}: {' '.join(str(exc).split())}")
    metrics = session_metrics(episodes, args.timing, args.aggregation)
    figures = figure_paths(folder / "session.mcap")
    plot = args.plot or figures.rally_length
    title = session_title(config, via="in-process", timing=args.timing, fallback=folder.name)
    if episodes:
        plot_rally_lengths(episodes, str(plot), timing=args.timing, title=title)
    ticks = (report.get("game_counters") or {}).get("ticks")
    culture = culture_figures(folder, config, episodes, figures, title,
                              ticks * float(config.get("tick_s", 0.06)) if ticks else None)
    if args.json:
        print(json.dumps({"metrics": metrics, "via": "in-process", "game_counters": report.get("game_counters"),
                          **({"culture": culture} if culture else {})}, indent=2, default=str))
        return 0
    print(f"timing: {args.timing}")
    print(f"{folder}: in-process session (episodes.csv, metrics.json; no MCAP)")
    print(f"rallies: {metrics['episodes']}  hits: {metrics['total_hits']}  timing: {args.timing}  "
          f"aggregation: {args.aggregation}")
    print(format_metrics(metrics))
    if episodes:
        print(f"plot: {plot}")
    print_culture(culture)
    return 0


def bridge_regions(config) -> Optional[dict]:
    """The bridge's regions (channels) from the session's layout setting, else the default layout; None (and a
    one-line warning) for a layout that does not load."""
    from cl_bridge.layout import LayoutError, load_layout

    params = config.get("agent_params") or {}
    try:
        layout = load_layout(params.get("layout") or None if isinstance(params, dict) else None)
    except LayoutError as exc:
        options.warn("analyze", f"no neural plot: {exc}")
        return None
    return {"motor up": layout.motor["up"], "motor down": layout.motor["down"],
            "sensory s0-s7": [ch for e, chs in layout.electrodes.items() if e.startswith("s") for ch in chs],
            "proprioceptive p0-p7": [ch for e, chs in layout.electrodes.items() if e.startswith("p")
                                     for ch in chs]}


def read_record_beside(path: Path):
    """The neural record in the log's folder (recorder/neural_record.py), or None: absent, or unreadable (one
    warning line; the counts of /bridge/spikes are used instead)."""
    from recorder.neural_record import NeuralRecordError, find_neural_record, read_neural_record

    found = find_neural_record(path.parent)
    if found is None:
        return None
    try:
        return read_neural_record(found)
    except NeuralRecordError as exc:
        options.warn("analyze", f"neural record not used: {exc}")
        return None


def record_summary(record) -> dict:
    return {"file": Path(record.path).name, "spikes": int(len(record.spikes.times_s)),
            "stims": int(len(record.stims.times_s)), "events": len(record.events), "rig_time": record.rig_time,
            "seconds": record.span_s[1] - record.span_s[0], "raw_samples": record.raw_samples is not None}


def plot_neural(log, path: Path, title: str, record=None) -> Optional[Path]:
    """The bridge's regions and their rates (from the neural record's spike times where it exists)."""
    from recorder.neural import plot_bridge_activity

    regions = bridge_regions(log.config)
    if regions is None:
        return None
    spikes = (record.spikes.times_s, record.spikes.channels, record.span_s) if record is not None and \
        record.rig_time else None
    plot_bridge_activity(log.neural, regions, log.episodes, str(path), title=f"{title}: the culture", spikes=spikes)
    return path


def culture_figures(folder: Path, config, episodes, figures, title: str, duration_s: Optional[float]) -> dict:
    """The culture's figures from what the session folder holds (nothing where it holds no culture's record);
    what they show, for the text and --json. A damaged record is a one-line warning, not the end of the analysis."""
    import zipfile

    import numpy as np

    from recorder import culture_activity as ca

    out: dict = {}
    try:
        activity = ca.load_activity(folder, duration_s)
        mapping = ca.load_mapping(folder)
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:  # a damaged file
        options.warn("analyze", f"the culture's record in {folder} is unreadable, no culture figures: "
                                f"{' '.join(str(exc).split())}")
        return out
    if activity is not None:
        regions = bridge_regions(config) or {}
        ca.plot_culture_activity(activity, episodes, str(figures.culture_activity), regions,
                                 title=f"{title}: the culture")
        out["activity"] = {**ca.burst_summary(activity), "figure": str(figures.culture_activity)}
    if mapping is not None:
        ca.plot_mapping_change(mapping, str(figures.culture_mapping), title=f"{title}: input -> motor mapping")
        change = mapping.change()
        i, j = np.unravel_index(int(np.abs(change).argmax()), change.shape)
        out["mapping"] = {"model": mapping.model, "minutes": [mapping.minutes[0], mapping.minutes[-1]],
                          "follow_index": [ca.follow_index(mapping.inputs, mapping.drive[0]),
                                           ca.follow_index(mapping.inputs, mapping.drive[-1])],
                          "largest_change": {"input": mapping.inputs[i], "region": mapping.regions[j],
                                             "from": float(mapping.drive[0][i, j]),
                                             "to": float(mapping.drive[-1][i, j])},
                          "mean_abs_change": float(np.abs(change).mean()), "figure": str(figures.culture_mapping)}
    return out


def print_culture(culture: dict) -> None:
    a, m = culture.get("activity"), culture.get("mapping")
    if a:
        print(f"culture: {a['spikes']} spikes of {a['units']} {a['unit']}s ({a['recorded_spikes']} recorded); "
              f"{a['bursts']} network bursts, {a['mean_bursts_per_minute']:.1f} per minute (per minute: "
              f"{' '.join(f'{x:g}' for x in a['bursts_per_minute'])}), {a['percent_spikes_in_bursts']:.0f} % of the "
              f"recorded spikes in bursts: {a['figure']}")
    if m:
        c = m["largest_change"]
        print(f"mapping ({m['model']}, minute {m['minutes'][0]:g} -> {m['minutes'][1]:.3g}): follow-the-ball index "
              f"{m['follow_index'][0]:+.2f} -> {m['follow_index'][1]:+.2f}; mean |change| {m['mean_abs_change']:.3g}, "
              f"largest {c['input']} -> {c['region']} {c['from']:.3g} -> {c['to']:.3g}: {m['figure']}")
