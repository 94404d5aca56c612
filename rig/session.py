"""A session end to end: the graph (or the in-process loop), then the outputs users read.

Outputs in the session folder:
    session.mcap        every message of the graph (graph runs only)
    episodes.csv        one row per rally, rebuilt from the MCAP (or from the loop in-process)
    game_episodes.csv   the game node's own table (graph runs), which episodes.csv must equal
    metrics.json        configuration, status, metrics (both timings), message counts, game statistics
    rally_length.png    rally length over the session
    agent_diagnostics.png  the agent's Gamma and NTE per rally, from the log (graph runs of agents that report them)
    logs/               one log per node
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import NamedTuple, Optional

from recorder.analysis import format_metrics, read_session_log
from recorder.metrics import WINDOWS, session_metrics
from recorder.plots import figure_paths, plot_agent_diagnostics, plot_rally_lengths, session_title
from rig.loop import run_session
from rig.orchestrator import run_graph
from rig_interfaces.config import SessionConfig
from rig_interfaces.contract import CMD_TOPIC, STATE_TOPIC
from rig_interfaces.trust import EXIT_UNSIGNED_BRIDGE, UNSIGNED_BRIDGE_REASON
from rig_interfaces.executor_choice import executor_name
from rig_interfaces.episode_table import episode_keys, read_episodes_csv, write_episodes_csv

SESSION_LOG = "session.mcap"  # in the session folder (the orchestrator's recorder writes it)


def run_graph_session(cfg: SessionConfig, out_dir: Path, mode: str = "lockstep", progress: Optional[bool] = None,
                      domain_id: Optional[int] = None, **kw) -> dict:
    result = run_graph(cfg, out_dir, mode=mode, domain_id=domain_id, progress=progress, **kw)
    if result.exit_codes.get("pong_game") == EXIT_UNSIGNED_BRIDGE:
        result.reason = UNSIGNED_BRIDGE_REASON
    report = {"config": cfg.to_dict(), "mode": mode, "via": "graph", "complete": result.complete,
              "status": result.reason, "exit_codes": result.exit_codes, "wall_s": round(result.wall_s, 3),
              "ros_domain_id": result.domain_id, "bad_status_lines": result.bad_status_lines,
              "contaminated": result.contaminated, "foreign_publishers": result.foreign,
              "bad_input": result.bad_input, "authenticated": result.authenticated}
    report["executor"] = executor_name()  # the rclpy executor every node spun (the environment they inherited)
    if result.scheduling:
        report["scheduling"] = result.scheduling
    if result.devices:  # the CL bridge's device: its backend (simulator or hardware) and system attributes
        report["devices"] = result.devices
        record = (result.devices.get("agent") or {}).get("neural_record")
        if record:  # the CL side's own recording, beside the MCAP (cl_bridge.neural_record)
            report["neural_record"] = record
    mcap_path = out_dir / SESSION_LOG
    if not mcap_path.exists():
        report["complete"] = False
        report["status"] += "; no session.mcap was written"
        _write_report(out_dir, report)
        return report
    try:
        log = read_session_log(str(mcap_path))
    except Exception as exc:  # e.g. a recorder killed before its first chunk: say so, keep the file
        report["complete"] = False
        report["status"] += f"; session.mcap is unreadable ({type(exc).__name__}: {exc})"
        _write_report(out_dir, report)
        return report
    episodes = log.episodes
    write_episodes_csv(str(out_dir / "episodes.csv"), episodes)
    game_csv = out_dir / "game_episodes.csv"
    game_episodes = read_episodes_csv(str(game_csv)) if game_csv.exists() else None
    report.update({
        "mcap_complete_file": log.complete_file,
        "message_counts": log.counts,
        "log_authenticated": log.authenticated,
        "unauthentic_messages": log.unauthentic,
        "game_end_statistics": log.end_stats,
        "log_matches_game_counters": (episode_keys(game_episodes) == episode_keys(episodes)
                                      if game_episodes is not None else None),
        "metrics": session_metrics(episodes),
        "metrics_paper_timing": session_metrics(episodes, timing="paper"),
        **authors_windows(cfg, episodes),
    })
    if log.end_stats is None:
        report["complete"] = False
    breaches = determinism_breaches(mode, log.end_stats, log.counts)
    if breaches and report["complete"]:
        report["complete"] = False
        report["status"] += "; " + "; ".join(breaches)
    ticks = (log.end_stats or {}).get("ticks")
    if ticks:
        report["ticks_per_s_wall"] = round(ticks / result.wall_s, 1)
    if episodes:
        title = session_title(cfg.to_dict(), via="graph", mode=mode)
        figures = figure_paths(mcap_path)
        plot_rally_lengths(episodes, str(figures.rally_length), title=title)
        plot_agent_diagnostics(log.diagnostics_per_episode, episodes, str(figures.agent_diagnostics),
                               title=f"{title}: agent diagnostics from the log")
    _write_report(out_dir, report)
    return report


def determinism_breaches(mode: str, end_stats: Optional[dict], counts: dict) -> list:
    """Why this session's log is not the whole session, or (LOCKSTEP) its table may not be the one its
    configuration and seed give on any other machine, at any load (empty: none). In any mode, every command the
    game played must be in the log: a sender the recorder never discovered would otherwise play unseen. In
    LOCKSTEP, a lockstep timeout plays a tick without its answer, and a log with fewer states than the game
    published lost samples (the recorder starved past the writers' history)."""
    if not end_stats:
        return []
    out = []
    played, logged = int(end_stats.get("commands_played", 0)), counts.get(CMD_TOPIC, 0)
    if logged < played:  # in any mode: a command the game played that the log lacks (its sender unseen by the recorder)
        out.append(f"the game played {played} commands and the log holds {logged}")
    if mode != "lockstep":
        return out
    if end_stats.get("timeouts"):
        out.append(f"{end_stats['timeouts']:g} lockstep timeout(s): ticks played without their answer, so the table "
                   f"is not the configuration's alone")
    states, ticks = counts.get(STATE_TOPIC, 0), int(end_stats.get("ticks", 0))
    if states < ticks + 1:  # the first state, then one per tick
        out.append(f"the log holds {states} of the game's {ticks + 1} states")
    return out


def authors_windows(cfg: SessionConfig, episodes) -> dict:
    """Hits per rally in minutes 0-5 / 5-20 under the session's timing switches (experiment/authors_timing.py),
    for metrics.json, when the session carries any (`rig run --profile authors`); {} otherwise. The switches
    change nothing the session plays: this is where they are read."""
    from experiment.authors_timing import session_windows
    from rig_interfaces import profile

    timing = {k: v for k, v in cfg.switches.items() if k in profile.read_by("timing")}
    if not timing:
        return {}
    early, late = session_windows(episodes, timing)
    return {"metrics_timing_switches": {"switches": timing, "average_rally_length_0_5": early,
                                        "average_rally_length_5_20": late}}


def run_inprocess_session(cfg: SessionConfig, out_dir: Path, record_culture: bool = True) -> dict:
    """`record_culture`: a culture session also writes the culture's spikes and mapping (write_culture_record)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    result = run_session(cfg, record_culture=record_culture)
    wall = time.monotonic() - t0
    write_episodes_csv(str(out_dir / "episodes.csv"), result.episodes)
    report = {"config": cfg.to_dict(), "mode": "lockstep", "via": "in-process", "complete": True,
              "status": "completed", "wall_s": round(wall, 3), "ticks_per_s_wall": round(result.ticks / wall, 1),
              "refused_frames": result.refused_frames, "capped": result.capped,
              "game_counters": {"ticks": result.ticks, "total_hits": result.total_hits},
              "metrics": session_metrics(result.episodes),
              "metrics_paper_timing": session_metrics(result.episodes, timing="paper"),
              **authors_windows(cfg, result.episodes)}
    record = getattr(result.player, "record", None)
    if record is not None:
        report["culture_activity"] = write_culture_record(record, out_dir, result.ticks * cfg.tick_s / 60.0)
    if result.episodes:
        plot_rally_lengths(result.episodes, str(figure_paths(out_dir / SESSION_LOG).rally_length),
                           title=session_title(cfg.to_dict(), via="in-process", mode="lockstep"))
    _write_report(out_dir, report)
    return report


CULTURE_SPIKES, CULTURE_MAPPING = "spikes.npz", "culture_mapping.json"


def write_culture_record(record, out_dir: Path, end_minute: float) -> dict:
    """spikes.npz (the culture's spikes: times in ms, unit index, and what a unit is) and culture_mapping.json
    (its input -> motor mapping over the session), for `rig analyze`; what metrics.json says of them."""
    import numpy as np

    t0 = time.process_time()
    record.finish(end_minute)
    arrays = record.arrays()
    np.savez_compressed(out_dir / CULTURE_SPIKES, **arrays)
    _write_json(out_dir / CULTURE_MAPPING, record.mapping())
    return {"spikes_file": CULTURE_SPIKES, "mapping_file": CULTURE_MAPPING, "unit": record.unit,
            "spikes": int(arrays["times_ms"].size), "spikes_bytes": (out_dir / CULTURE_SPIKES).stat().st_size,
            "mapping_snapshots": len(record.mapping_minutes), "write_cpu_s": round(time.process_time() - t0, 3)}


def summary_text(report: dict, out_dir: Path) -> str:
    cfg = report["config"]
    lines = [f"session: agent={cfg['agent']} {cfg['agent_params'] or ''} seed={cfg['seed']} "
             f"condition={cfg['condition']} via={report['via']} mode={report['mode']}",
             f"status:  {session_status(report)} - {report['status']}"]
    m = report.get("metrics")
    if m:
        counters = game_counters(report)
        minutes = simulated_minutes(report)
        lines.append(f"hits: {hits_text(m['total_hits'], counters.get('total_hits'))}  simulated: {minutes:.1f} min"
                     f"  wall: {report['wall_s']:.1f} s" + (f"  ({report['ticks_per_s_wall']:.0f} ticks/s)"
                                                        if "ticks_per_s_wall" in report else ""))
        lines.append(rally_accounting(m) + "; the table's windows")
        paper = report.get("metrics_paper_timing")
        indent = " " * len("rallies: ")
        if paper and minutes < PAPER_TIMING_MIN_MINUTES:
            lines.append(f"{indent}paper timing: n/a (it spreads the rallies over 20 min; this session is under "
                         f"{PAPER_TIMING_MIN_MINUTES:g} min)")
        elif paper:
            lines.append(indent + rally_accounting(paper)[len("rallies: "):]
                         + "; rally i of N at i*20/N min, as `rig report` places them")
        lines.append(format_metrics(m))
    if report.get("log_matches_game_counters") is not None:
        lines.append(f"MCAP episode table equals the game's own counters: {report['log_matches_game_counters']}")
    if report.get("capped") or (report.get("game_end_statistics") or {}).get("capped"):
        lines.append(f"NOTE: stopped at the {cfg['cap_minutes']:g}-minute safety cap before the protocol's end "
                     f"(an agent that never misses a near-flat serve); the open rally is not in the table")
    if report.get("unauthentic_messages"):
        lines.append("kept apart as unauthentic (not in the table): " + ", ".join(
            f"{t} {n}" for t, n in sorted(report["unauthentic_messages"].items())))
    if report.get("foreign_publishers"):
        lines.append("foreign publishers: " + "; ".join(report["foreign_publishers"]))
    if report.get("bad_input"):
        lines.append("refused input: " + "; ".join(f"{node}: " + ", ".join(f"{k}={v}" for k, v in r.items())
                                                  for node, r in report["bad_input"].items()))
    if report.get("refused_frames"):
        lines.append(f"safety envelope refused {report['refused_frames']} frames")
    stats = report.get("game_end_statistics") or {}
    if stats:
        keys = ("timeouts", "late", "stale", "malformed", "latency_median_ms", "latency_p99_ms")
        lines.append("game: " + ", ".join(f"{k}={stats[k]:g}" for k in keys if k in stats))
    for entry in (report.get("scheduling") or {}).values():
        if entry.get("note"):
            lines.append("scheduling: " + entry["note"])
    if report.get("message_counts"):
        lines.append("messages: " + ", ".join(f"{t}={n}" for t, n in report["message_counts"].items()))
    culture = report.get("culture_activity")
    if culture:
        lines.append(f"culture: {culture['spikes']} spikes ({culture['unit']}s) in {culture['spikes_file']}, the "
                     f"input -> motor mapping at {culture['mapping_snapshots']} times in {culture['mapping_file']}: "
                     f"`rig analyze {out_dir}` draws them")
    lines.append(f"outputs: {out_dir}/ (" + ", ".join(
        p.name for p in sorted(out_dir.iterdir()) if p.is_file()) + ")")
    return "\n".join(lines)


# the paper's time-stamping puts rally i of N at i*20/N min whatever the session's length: for a session shorter
# than the first window, its 0-5 / 5-20 split says nothing about the session
PAPER_TIMING_MIN_MINUTES = WINDOWS[0][1]


def game_counters(report: dict) -> dict:
    """The game's own counters at the end (its `end` event in a graph session): ticks and total_hits."""
    stats = report.get("game_end_statistics") or report.get("game_counters") or {}
    return {k: int(stats[k]) for k in ("ticks", "total_hits") if k in stats}


def simulated_minutes(report: dict) -> float:
    """The session's simulated length: the game's ticks (the episode table ends with its last closed rally)."""
    ticks = game_counters(report).get("ticks")
    if ticks is None:
        return report["metrics"]["session_minutes"]
    return ticks * float(report["config"]["tick_s"]) / 60.0


def hits_text(table_hits: int, game_hits: Optional[int]) -> str:
    """'10 (rally open: 10 not in the table)' where the game counted hits of a rally that never closed."""
    if game_hits is None or game_hits <= table_hits:
        return f"{table_hits}"
    return f"{game_hits} (rally open: {game_hits - table_hits} not in the table)"


def rally_accounting(m: dict) -> str:
    """Where every rally went: 'rallies: 70 = 16 in 0-5 + 48 in 5-20 + 6 after 20 min (simulated timing)'."""
    w = m["windows"]
    inside = " + ".join(f"{s['rallies']} in {name}" for name, s in w.items())
    return (f"rallies: {m['episodes']} = {inside} + {m['rallies_after_20_min']} after 20 min "
            f"({m['timing']} timing)")


def session_status(report: dict) -> str:
    """COMPLETE only for a finished session that nothing outside it touched; CONTAMINATED if anything did."""
    if report.get("contaminated"):
        return "CONTAMINATED"
    if report.get("authenticated") is False:  # an unsigned outside bridge played: nobody can tell who did
        return "UNAUTHENTICATED"
    return "COMPLETE" if report["complete"] else "INCOMPLETE"


def exit_code(report: dict) -> int:
    """0 complete and clean, 2 incomplete, 3 contaminated (foreign publishers or input no session node sends),
    4 unauthenticated (an unsigned outside bridge, allowed by --unauthenticated-bridge)."""
    return {"COMPLETE": 0, "INCOMPLETE": 2, "CONTAMINATED": 3, "UNAUTHENTICATED": 4}[session_status(report)]


def _write_report(out_dir: Path, report: dict) -> None:
    report["verdict"] = session_status(report)
    _write_json(out_dir / "metrics.json", report)


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, default=str, allow_nan=True) + "\n")


class GraphOutcome(NamedTuple):
    """What the experiment's runner interface asks of a session (as rig.loop.SessionResult has it)."""

    episodes: list
    diagnostics: list
    ticks: int
    refused_frames: int


class GraphRunner:
    """Plays a sweep's sessions through the graph, one folder per session under `out_dir` (picklable, so the
    experiment package can call it like rig.loop.run_session without importing rig)."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)

    def __call__(self, cfg: SessionConfig) -> GraphOutcome:
        folder = self.out_dir / f"{cfg.agent}-{cfg.digest()}" / f"seed-{cfg.seed}"
        report = run_graph_session(cfg, folder, progress=False)
        if session_status(report) != "COMPLETE":
            raise RuntimeError(f"graph session {session_status(report).lower()}: {report.get('status')} (logs in {folder / 'logs'})")
        log = read_session_log(str(folder / "session.mcap"))
        # the encoder node logs its refusals but the game's `end` event does not carry them: unknown here (-1)
        return GraphOutcome(log.episodes, log.diagnostics_per_episode, int((log.end_stats or {}).get("ticks", 0)),
                            -1)
