"""Run every group of the paper (random = the IS control, AIF-1, DP-2/5/10/20, CFL-1/2/3/4/8/16/32) for many
seeds, in-process on all local cores (or on a Dask cluster), and write tidy tables to --out:
    rallies.csv      one row per rally of every session (group, seed, episode, start/end in simulated minutes,
                     paper_start_min, hits, ace, long)
    diagnostics.csv  one row per rally: the agent's Gamma, TE and NTE of B / C / CL at its last act
    sessions.csv     one row per session (status, hits, ticks, wall time)
    failures.csv     one row per failed session (group, seed, config, error); the sweep goes on without it
    config.json      everything needed to reproduce the run (versions, git commit, source fingerprint)
Sessions are cached under --out/cache: an interrupted sweep resumes where it stopped, a finished one
re-writes its tables at once. Then: `rig report DIR`.
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
from pathlib import Path

from rig.argtypes import non_negative_int as _non_negative_int
from rig.argtypes import positive_int as _positive_int
import experiment.ablation  # noqa: F401  registers its preset (and its report) before PRESETS is read
import experiment.culture  # noqa: F401  the same
from experiment.spec import PRESETS
from rig.commands import options

SUMMARY = "run the paper's sweep of groups x seeds (cached, parallel)"
SYNOPSIS = (f"--preset {'|'.join(sorted(PRESETS))} --out DIR [--groups G1,G2,...] [--seeds N] [--jobs N]\n"
            "[--scheduler tcp://HOST:PORT] [--profile authors] [--switch NAME=VALUE ...] [--report]")


def _groups(text: str):
    from experiment.spec import SweepError, parse_groups

    try:
        parse_groups(text)  # validate now, for the error message; build later, with --dp-replan
        return text
    except SweepError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _dp_replan(text: str) -> str:
    from experiment.spec import SweepError, check_dp_replan

    try:
        return check_dp_replan(text)
    except SweepError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(ex) -> None:
    from experiment.spec import DP_SWEEP_AUDIT, DP_SWEEP_REPLAN, VIAS

    ex.add_argument("--out", type=Path, required=True, help="output folder (reused: cached sessions are kept)")
    ex.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                    help="; ".join(f"{p.name}: {p.about}" for p in PRESETS.values()) + " (default paper)")
    ex.add_argument("--groups", type=_groups, default=None, metavar="G1,G2,...",
                    help="comma-separated groups instead of the preset's, e.g. random,CFL-4,DP-5")
    ex.add_argument("--seeds", type=_positive_int, default=None, metavar="N", help="seeds per group (preset's by default)")
    ex.add_argument("--first-seed", type=_non_negative_int, default=0, help="seeds are FIRST..FIRST+N-1 (default 0)")
    options.add_length_arguments(ex, episodes_default="70")
    options.add_condition_argument(ex)
    ex.add_argument("--jobs", type=_positive_int, default=None,
                    help=f"local worker processes (default all cores: {os.cpu_count()}); 1 = in this process")
    ex.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="run the sessions on this Dask scheduler instead (needs the 'cluster' extra)")
    ex.add_argument("--via", choices=VIAS, default="in-process",
                    help="in-process (default) or graph: every session through the ROS 2 graph, one at a time "
                         "(slow; for a few seeds; must run inside `unshare -n`)")
    ex.add_argument("--dp-replan", type=_dp_replan, default=DP_SWEEP_REPLAN, metavar="CADENCE",
                    help=f"when DP-T groups re-plan (default {DP_SWEEP_REPLAN}: after every hit / miss, at rally "
                         f"starts, where the plan's best action at the state acted in leads the next by at most the "
                         f"drift the agent measured of its own plans since that plan was made, and at least every "
                         f"64 ticks; ~0.05 %% of acts differ from every-tick planning): outcome[+N][+drift:K], N, or "
                         f"change (whenever the model changed, i.e. every tick: the dp agent's own default, 8-14x "
                         f"the plans)")
    ex.add_argument("--dp-audit", type=_non_negative_int, default=DP_SWEEP_AUDIT, metavar="A",
                    help=f"DP groups compare their action with every-tick planning on ~1 in A rally acts (default "
                         f"{DP_SWEEP_AUDIT}; 0 = off); `rig report` prints the disagreement. It changes nothing the "
                         f"sessions do, but A enters the group parameters (and the cache key)")
    options.add_profile_arguments(ex)
    options.add_no_progress_argument(ex)
    ex.add_argument("--report", action="store_true", help="write the report (default options) when done")


def run(args) -> int:
    from experiment.executors import SweepInterrupted, run_sweep
    from experiment.spec import PRESETS, SweepError, spec_from_preset

    try:
        switches = options.profile_switches(args)
        spec = spec_from_preset(args.preset, groups=args.groups, seeds=args.seeds, first_seed=args.first_seed,
                                episodes=args.episodes, minutes=args.minutes, condition=args.condition,
                                via=args.via, dp_replan=args.dp_replan, dp_audit=args.dp_audit,
                                switches=switches)
    except (SweepError, ValueError) as exc:
        raise SystemExit(f"rig experiment: error: {exc}")
    if args.via == "graph":
        if args.scheduler:
            raise SystemExit("rig experiment: error: graph sessions run here, one at a time; drop --scheduler "
                             "for --via graph")
        if not _private_network():
            raise SystemExit("rig experiment: error: --via graph starts DDS participants; run it inside a private "
                             "network namespace: unshare -n sh -c 'ip link set lo up; rig experiment ...'")
        from rig.session import GraphRunner

        # one graph at a time, in this process: each session is a whole node graph of its own
        runner, jobs = GraphRunner(args.out / "graph"), 1
    else:
        from rig.loop import run_session

        runner, jobs = run_session, args.jobs
    progress = None
    if not args.no_progress:
        from rig.progress import ProgressBar

        progress = functools.partial(ProgressBar, label="sweep", unit="sessions")
    n = len(spec.groups) * len(spec.seeds)
    print(f"experiment: {len(spec.groups)} groups x {len(spec.seeds)} seeds = {n} sessions of "
          + (f"{spec.episodes} episodes" if spec.episodes else f"{spec.minutes:g} min")
          + f", {spec.via}, " + (f"Dask at {args.scheduler}" if args.scheduler else
                                 f"{jobs or os.cpu_count()} local jobs") + f" -> {args.out}", file=sys.stderr)
    try:
        res = run_sweep(spec, args.out, runner, jobs=jobs, scheduler=args.scheduler, progress=progress)
    except SweepError as exc:
        raise SystemExit(f"rig experiment: error: {exc}")
    except SweepInterrupted as stop:
        # one line: the progress bar, if any, has already ended its own
        print(f"rig experiment: interrupted; kept {stop.kept} finished sessions (+{stop.cached} cached before) in "
              f"{args.out / 'cache'}, {stop.not_run} not run: run the same command again to resume", file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # before the sessions started or while the tables were written
        print(f"rig experiment: interrupted; finished sessions are cached in {args.out / 'cache'}: run the same "
              f"command again to resume", file=sys.stderr)
        return 130
    print(f"sessions: {n} ({res.computed} computed, {res.cached} from cache, {len(res.failures)} failed) "
          f"in {res.wall_s:.1f} s")
    for f in res.failures[:20]:
        print(f"  FAILED {f['group']} seed {f['seed']}: {f['error']}  config={f['config']}")
    if len(res.failures) > 20:
        print(f"  ... {len(res.failures) - 20} more in {args.out / 'failures.csv'}")
    print(f"tables: {args.out}/rallies.csv, diagnostics.csv, sessions.csv, failures.csv, config.json")
    if args.report:
        from experiment.report import write_report

        print(f"report: {(PRESETS[spec.preset].report or write_report)(args.out)}")
    else:
        print(f"next: rig report {args.out}")
    return 2 if res.failures else 0


def _private_network() -> bool:
    """Only loopback in this network namespace (/proc/net/dev is per namespace)."""
    with open("/proc/net/dev") as f:
        return {line.split(":")[0].strip() for line in f.readlines()[2:]} <= {"lo"}
