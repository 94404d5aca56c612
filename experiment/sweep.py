"""The paper's experiment as a sweep: groups x seeds of sessions, cached, parallel, failure-isolated, tidy tables.

    groups    'random' (the IS control), 'AIF-1', 'DP-T' (DPEFE, horizon T), 'CFL-T' (memory T)
    presets   paper: the paper's 13 groups x 100 seeds x 70 episodes; quick: the same groups x 10 seeds
    cache     DIR/cache/<key>/<seed>.json, one small file per session, written atomically (tmp + rename), so a
              killed sweep never leaves a half-written entry and a rerun computes only what is missing.
              <key> hashes everything a session depends on except its seed: the SessionConfig, the path
              (in-process or graph) and a fingerprint of the simulation's source files, so editing an agent
              invalidates its cached sessions while editing a report does not.
    running   in this process (jobs = 1), a local process pool (jobs > 1), a Dask cluster (scheduler address),
              or, with via='graph', one ROS 2 graph session at a time (must be inside `unshare -n`).
    failures  an exception in a session becomes a row of DIR/failures.csv (group, seed, config, error); it is
              not cached, so a rerun tries it again; the other sessions go on.
    outputs   DIR/rallies.csv, DIR/diagnostics.csv, DIR/sessions.csv, DIR/failures.csv, DIR/config.json
              (column meanings: docs/experiment.md).
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple

from rig.loop import SessionConfig

ROOT = Path(__file__).resolve().parents[1]

PAPER_GROUPS: Tuple[str, ...] = ("random", "AIF-1", "DP-2", "DP-5", "DP-10", "DP-20", "CFL-1", "CFL-2", "CFL-3",
                                 "CFL-4", "CFL-8", "CFL-16", "CFL-32")
PRESETS: Dict[str, dict] = {
    "paper": {"groups": PAPER_GROUPS, "seeds": 100, "episodes": 70},
    "quick": {"groups": PAPER_GROUPS, "seeds": 10, "episodes": 70},
}
VIAS = ("in-process", "graph")
# DP-T groups re-plan after every hit / miss and at every rally start on the current model ('outcome'), not on
# every tick (the dp agent's own default, 'change'): every-tick planning makes the DP groups ~20-90 CPU-s per
# session and the paper preset ~2 hours on 2 cores, while the plan already gives Q(u|s) for every state, so the
# agent always acts on its current observation. `rig experiment --dp-replan change` restores the agent default.
DP_REPLANS = ("outcome", "change")
DP_SWEEP_REPLAN = "outcome"
DIAG_KEYS = ("gamma", "te_b", "te_c", "te_cl", "p_up", "p_down", "p_stay", "plan_ms")
TE_KEYS = ("te_b", "te_c", "te_cl")
CACHE_FORMAT = 1  # bump when the cache entry layout changes

# What a session's outcome depends on. Only these files enter the fingerprint: a change to the sweep, the
# statistics or the report must not invalidate hours of cached sessions.
SIM_SOURCES = ("pong_game_node", "stim_encoder", "agent_node", "rig/loop.py", "rig/seeding.py")
GRAPH_SOURCES = ("rig/contract.py", "rig/orchestrator.py", "rig/session.py", "rig/dds.py", "rig/runtime.py",
                 "rig/fastdds_loopback.xml", "recorder/node.py", "recorder/mcap_io.py", "recorder/episodes.py",
                 "recorder/analysis.py")


class SweepError(ValueError):
    """A sweep that cannot start: bad group, bad arguments, missing optional dependency."""


# ---------------------------------------------------------------------------------------------- groups


@dataclass(frozen=True)
class Group:
    name: str
    agent: str
    params: Dict[str, object] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"name": self.name, "agent": self.agent, "params": dict(self.params)}


_GROUP_RE = re.compile(r"^(DP|CFL)-(\d+)$", re.IGNORECASE)


def parse_group(name: str, dp_replan: str = DP_SWEEP_REPLAN) -> Group:
    """'random', 'AIF-1', 'DP-T' or 'CFL-T' (any T >= 1) -> the agent and its parameters."""
    if dp_replan not in DP_REPLANS:
        raise SweepError(f"dp_replan must be one of {', '.join(DP_REPLANS)}, got {dp_replan!r}")
    text = name.strip()
    if text.lower() == "random":
        return Group("random", "random", {})
    if text.upper() == "AIF-1":
        return Group("AIF-1", "aif", {})
    m = _GROUP_RE.match(text)
    if m and int(m.group(2)) >= 1:
        kind, t = m.group(1).upper(), int(m.group(2))
        if kind == "DP":
            return Group(f"DP-{t}", "dp", {"horizon": t, "replan": dp_replan})
        return Group(f"CFL-{t}", "cfl", {"memory": t})
    raise SweepError(f"unknown group {name!r}; valid groups: {', '.join(PAPER_GROUPS)} "
                     f"(or DP-T / CFL-T for any whole T >= 1)")


def parse_groups(text_or_names, dp_replan: str = DP_SWEEP_REPLAN) -> Tuple[Group, ...]:
    names = text_or_names.split(",") if isinstance(text_or_names, str) else list(text_or_names)
    names = [n for n in (s.strip() for s in names) if n]
    if not names:
        raise SweepError(f"no groups given; valid groups: {', '.join(PAPER_GROUPS)}")
    groups = tuple(parse_group(n, dp_replan) for n in names)
    seen = set()
    for g in groups:
        if g.name in seen:
            raise SweepError(f"group {g.name} is given twice")
        seen.add(g.name)
    return groups


def cost_rank(group: Group) -> float:
    """A rough cost order (DP planning >> model learning >> CFL / random), used only to start the slowest
    sessions first so the pool is not left waiting on a long tail."""
    if group.agent == "dp":
        return 100.0 + float(group.params.get("horizon", 2))
    return {"aif": 10.0, "cfl": 1.0}.get(group.agent, 0.0)


# ---------------------------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class SweepSpec:
    groups: Tuple[Group, ...]
    seeds: Tuple[int, ...]
    episodes: Optional[int] = 70
    minutes: Optional[float] = None
    condition: str = "stimulus"
    tick_s: float = 0.06
    via: str = "in-process"
    preset: Optional[str] = None

    def __post_init__(self) -> None:
        if not self.groups:
            raise SweepError("a sweep needs at least one group")
        if not self.seeds:
            raise SweepError("a sweep needs at least one seed")
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise SweepError(f"seeds must be non-negative integers, got {self.seeds!r}")
        if (self.episodes is None) == (self.minutes is None):
            raise SweepError("give exactly one of episodes and minutes")
        if self.via not in VIAS:
            raise SweepError(f"via must be one of {VIAS}, got {self.via!r}")

    def config(self, group: Group, seed: int) -> SessionConfig:
        return SessionConfig(seed=seed, agent=group.agent, agent_params=dict(group.params),
                             condition=self.condition, episodes=self.episodes, minutes=self.minutes,
                             tick_s=self.tick_s)


def spec_from_preset(preset: str, **overrides) -> SweepSpec:
    if preset not in PRESETS:
        raise SweepError(f"unknown preset {preset!r}; valid presets: {', '.join(PRESETS)}")
    p = dict(PRESETS[preset])
    groups = overrides.pop("groups", None) or p["groups"]
    n_seeds = overrides.pop("seeds", None) or p["seeds"]
    first_seed = overrides.pop("first_seed", 0)
    dp_replan = overrides.pop("dp_replan", DP_SWEEP_REPLAN)
    minutes = overrides.pop("minutes", None)
    episodes = overrides.pop("episodes", None)
    if minutes is None and episodes is None:
        episodes = p["episodes"]
    return SweepSpec(groups=parse_groups(groups, dp_replan) if not isinstance(groups[0], Group) else tuple(groups),
                     seeds=tuple(range(first_seed, first_seed + n_seeds)), episodes=episodes, minutes=minutes,
                     preset=preset, **overrides)


# ---------------------------------------------------------------------------------------------- cache


def source_fingerprint(via: str = "in-process") -> str:
    """sha256 over the simulation's source files (names and bytes), so stale cache entries are never reused."""
    h = hashlib.sha256()
    for rel in SIM_SOURCES + (GRAPH_SOURCES if via == "graph" else ()):
        p = ROOT / rel
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            if f.is_file():
                h.update(str(f.relative_to(ROOT)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def cache_key(cfg: SessionConfig, via: str, fingerprint: str) -> str:
    d = cfg.to_dict()
    d.pop("seed")
    return hashlib.sha256(_canonical({"config": d, "via": via, "code": fingerprint,
                                      "format": CACHE_FORMAT}).encode()).hexdigest()[:16]


def cache_path(out_dir: Path, key: str, seed: int) -> Path:
    return out_dir / "cache" / key / f"{seed}.json"


def write_atomic(path: Path, text: str) -> None:
    """Write to a temporary file in the same folder, fsync, then rename over the target: readers see the old
    file or the whole new one, never a torn one (a killed sweep leaves at most a stray .tmp, ignored)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def read_cache(path: Path, key: str) -> Optional[dict]:
    """The entry, or None if missing or not a complete entry for this key (then it is recomputed)."""
    try:
        entry = json.loads(path.read_text())
    except (FileNotFoundError, ValueError):
        return None
    if not isinstance(entry, dict) or entry.get("key") != key or "episodes" not in entry:
        return None
    return entry


# ---------------------------------------------------------------------------------------------- one session


def run_one(cfg: SessionConfig, via: str = "in-process", graph_dir: Optional[str] = None) -> dict:
    """One session -> a cache payload (episode rows as ints, diagnostics per episode). Never raises: an error is
    returned as {'error': ...} so a pool or a Dask cluster treats it like any result."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        if via == "graph":
            episodes, diags, ticks, refused = _run_graph(cfg, Path(graph_dir))
        else:
            from rig.loop import run_session

            r = run_session(cfg)
            episodes, diags, ticks, refused = r.episodes, r.diagnostics, r.ticks, r.refused_frames
        return {
            "episodes": [[e.episode, e.start_tick, e.end_tick, e.hits] for e in episodes],
            "diagnostics": [{k: _num(d.get(k, math.nan)) for k in DIAG_KEYS} for d in diags],
            "ticks": int(ticks), "refused_frames": int(refused), "wall_s": time.perf_counter() - t0,
            # CPU seconds of this process: on a shared machine the honest cost (graph sessions: the
            # orchestrator's only, the nodes are other processes)
            "cpu_s": time.process_time() - c0,
        }
    except Exception as exc:  # isolate: the sweep records it and goes on
        return {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - t0}


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _run_graph(cfg: SessionConfig, out_dir: Path):
    from recorder.analysis import read_session_log
    from rig.session import run_graph_session

    report = run_graph_session(cfg, out_dir, progress=False)
    if not report.get("complete"):
        raise RuntimeError(f"graph session incomplete: {report.get('status')} (logs in {out_dir / 'logs'})")
    log = read_session_log(str(out_dir / "session.mcap"))
    ticks = int((log.end_stats or {}).get("ticks", 0))
    # the encoder node logs its refusals but the game's 'end' event does not carry them: unknown here (-1)
    return log.episodes, log.diagnostics_per_episode, ticks, -1


# ---------------------------------------------------------------------------------------------- the sweep


@dataclass
class Task:
    group: Group
    seed: int
    cfg: SessionConfig
    key: str


@dataclass
class SweepResult:
    out_dir: Path
    computed: int
    cached: int
    failures: List[dict]
    wall_s: float
    sessions: List[dict]  # one row per (group, seed), as in sessions.csv


def plan_tasks(spec: SweepSpec, fingerprint: str) -> List[Task]:
    tasks = []
    for g in spec.groups:
        for s in spec.seeds:
            cfg = spec.config(g, s)
            tasks.append(Task(g, s, cfg, cache_key(cfg, spec.via, fingerprint)))
    return tasks


def validate_groups(spec: SweepSpec) -> None:
    """Build each group's agent once so a misspelt parameter fails before any session runs... unless the
    caller wants failure isolation exercised (run_sweep(validate=False))."""
    from agent_node.agents import make_agent

    for g in spec.groups:
        try:
            make_agent(g.agent, **g.params)
        except ValueError as exc:
            raise SweepError(f"group {g.name}: {exc}") from None


def run_sweep(spec: SweepSpec, out_dir: Path, jobs: Optional[int] = None, scheduler: Optional[str] = None,
              progress: Optional[bool] = None, validate: bool = True,
              on_session: Optional[Callable[[Task, dict], None]] = None) -> SweepResult:
    """Run every (group, seed) not yet in the cache, then (re)write the tables from the cache.

    jobs: local worker processes (default os.cpu_count(); 1 = in this process). scheduler: a Dask scheduler
    address (tcp://host:port) instead of local processes. via='graph' runs sessions one at a time here."""
    from rig.progress import ProgressBar

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if validate:
        validate_groups(spec)
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if jobs < 1:
        raise SweepError(f"jobs must be >= 1, got {jobs}")
    if spec.via == "graph" and scheduler:
        raise SweepError("graph sessions run here, one at a time; drop --scheduler for --via graph")
    t0 = time.monotonic()
    fingerprint = source_fingerprint(spec.via)
    tasks = plan_tasks(spec, fingerprint)
    todo = [t for t in tasks if read_cache(cache_path(out_dir, t.key, t.seed), t.key) is None]
    # slowest first: a long DP session started last would leave the other cores idle at the end
    todo.sort(key=lambda t: (-cost_rank(t.group), t.seed))
    failures: List[dict] = []
    bar = ProgressBar(len(todo), label="sweep", unit="sessions", enabled=progress)
    done = 0

    def finish(task: Task, payload: dict) -> None:
        nonlocal done
        done += 1
        if "error" in payload:
            failures.append({"group": task.group.name, "seed": task.seed, "config": _canonical(task.cfg.to_dict()),
                             "error": payload["error"], "traceback": payload.get("traceback", "")})
        else:
            entry = dict(payload, key=task.key, group=task.group.name, seed=task.seed, via=spec.via,
                         config=task.cfg.to_dict())
            write_atomic(cache_path(out_dir, task.key, task.seed), json.dumps(entry, default=str))
        if on_session:
            on_session(task, payload)
        bar.update(done, extra=f"({len(failures)} failed)" if failures else "")

    try:
        if not todo:
            pass
        elif spec.via == "graph":
            for t in todo:
                finish(t, run_one(t.cfg, "graph", str(out_dir / "graph" / t.group.name / f"seed-{t.seed}")))
        elif scheduler:
            _run_dask(todo, scheduler, finish)
        elif jobs == 1:
            for t in todo:
                finish(t, run_one(t.cfg))
        else:
            _run_pool(todo, jobs, finish)
    finally:
        bar.close()
    wall = time.monotonic() - t0
    sessions = write_tables(spec, tasks, out_dir, failures, fingerprint, computed=len(todo) - len(failures),
                            wall_s=wall)
    return SweepResult(out_dir, len(todo) - len(failures), len(tasks) - len(todo), failures, wall, sessions)


def _run_pool(todo: List[Task], jobs: int, finish) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)))
    try:
        futures = {pool.submit(run_one, t.cfg): t for t in todo}
        for fut in as_completed(futures):
            finish(futures[fut], _result_or_error(fut))
    except BaseException:
        # Ctrl-C or a failing callback: drop the queue instead of running it to the end (what the context
        # manager's shutdown(wait=True) would do); finished sessions are already in the cache
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _run_dask(todo: List[Task], scheduler: str, finish) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("--scheduler needs Dask: pip install 'dishbrain-rig[cluster]' "
                         "(that is dask[distributed])") from None
    if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise SweepError(f"scheduler must be an address like tcp://127.0.0.1:8786, got {scheduler!r}")
    try:
        client = Client(scheduler, timeout="20s")
    except OSError as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        # pure=False: a session is cheap to name but must run even if an identical key was seen before
        futures = {client.submit(run_one, t.cfg, key=f"session-{t.key}-{t.group.name}-{t.seed}", pure=False): t
                   for t in todo}
        for fut in as_completed(list(futures)):
            finish(futures[fut], _result_or_error(fut))
    finally:
        client.close()


def _result_or_error(fut) -> dict:
    """A future's payload; a worker that died (not an exception inside the session) is a failure too."""
    try:
        return fut.result()
    except Exception as exc:
        return {"error": f"worker failed: {type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


# ---------------------------------------------------------------------------------------------- tables

RALLY_COLUMNS = ("group", "agent", "seed", "episode", "start_tick", "end_tick", "start_min", "end_min",
                 "paper_start_min", "hits", "ace", "long")
DIAG_COLUMNS = ("group", "seed", "episode", "paper_start_min", "gamma", "te_b", "te_c", "te_cl", "nte_b", "nte_c",
                "nte_cl", "p_up", "p_down", "p_stay", "plan_ms")
SESSION_COLUMNS = ("group", "agent", "params", "seed", "status", "episodes", "total_hits", "ticks",
                   "refused_frames", "wall_s", "cpu_s", "cache_key")
FAILURE_COLUMNS = ("group", "seed", "config", "error")
PAPER_SESSION_MIN = 20.0


def nte(values: Sequence[float]) -> List[float]:
    """NTE = TE / max TE over the session (the paper's max-norm); NaN where TE is NaN or the max is not > 0."""
    finite = [v for v in values if math.isfinite(v)]
    top = max(finite) if finite else math.nan
    if not (top > 0):
        return [math.nan] * len(values)
    return [v / top if math.isfinite(v) else math.nan for v in values]


def write_tables(spec: SweepSpec, tasks: List[Task], out_dir: Path, failures: List[dict], fingerprint: str,
                 computed: int, wall_s: float) -> List[dict]:
    """Rebuild every table from the cache, in group then seed order (so the tables never depend on the order
    sessions finished in), and write config.json."""
    rallies, diags, sessions = [], [], []
    failed = {(f["group"], f["seed"]) for f in failures}
    for t in tasks:
        entry = read_cache(cache_path(out_dir, t.key, t.seed), t.key)
        row = {"group": t.group.name, "agent": t.group.agent, "params": _canonical(t.group.params),
               "seed": t.seed, "cache_key": t.key}
        if entry is None:
            sessions.append(dict(row, status="failed" if (t.group.name, t.seed) in failed else "missing",
                                 episodes=0, total_hits=0, ticks=0, refused_frames=0, wall_s=math.nan,
                                 cpu_s=math.nan))
            continue
        eps = entry["episodes"]
        n = len(eps)
        sessions.append(dict(row, status="ok", episodes=n, total_hits=sum(e[3] for e in eps), ticks=entry["ticks"],
                             refused_frames=entry["refused_frames"], wall_s=entry["wall_s"],
                             cpu_s=entry.get("cpu_s", math.nan)))
        for i, (ep, st, et, hits) in enumerate(eps):
            rallies.append({"group": t.group.name, "agent": t.group.agent, "seed": t.seed, "episode": ep,
                            "start_tick": st, "end_tick": et, "start_min": st * spec.tick_s / 60.0,
                            "end_min": et * spec.tick_s / 60.0, "paper_start_min": i * PAPER_SESSION_MIN / n,
                            "hits": hits, "ace": int(hits == 0), "long": int(hits >= 3)})
        d = entry["diagnostics"]
        norm = {k: nte([_num(x.get(k)) for x in d]) for k in TE_KEYS}
        for i, x in enumerate(d):
            diags.append({"group": t.group.name, "seed": t.seed, "episode": eps[i][0] if i < n else i,
                          "paper_start_min": i * PAPER_SESSION_MIN / n if n else math.nan,
                          **{k: _num(x.get(k)) for k in DIAG_KEYS},
                          **{f"n{k}": norm[k][i] for k in TE_KEYS}})
    _write_csv(out_dir / "rallies.csv", RALLY_COLUMNS, rallies)
    _write_csv(out_dir / "diagnostics.csv", DIAG_COLUMNS, diags)
    _write_csv(out_dir / "sessions.csv", SESSION_COLUMNS, sessions)
    _write_csv(out_dir / "failures.csv", FAILURE_COLUMNS, failures)
    config = {
        "preset": spec.preset,
        "groups": [dict(g.to_dict(), cache_key=next(t.key for t in tasks if t.group == g)) for g in spec.groups],
        "seeds": list(spec.seeds), "episodes": spec.episodes, "minutes": spec.minutes,
        "condition": spec.condition, "tick_s": spec.tick_s, "via": spec.via,
        "session_config_example": tasks[0].cfg.to_dict(),
        "source_fingerprint": fingerprint, "git": git_state(), "python": sys.version.split()[0],
        "platform": platform.platform(), "versions": package_versions(),
        "last_run": {"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "wall_s": round(wall_s, 3),
                     "sessions": len(tasks), "computed": computed, "failed": len(failures),
                     "cached": len(tasks) - computed - len(failures)},
        "reproduce": reproduce_command(spec),
    }
    write_atomic(out_dir / "config.json", json.dumps(config, indent=2, default=str) + "\n")
    return sessions


def _write_csv(path: Path, columns, rows: Iterable[dict]) -> None:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    write_atomic(path, buf.getvalue())


def reproduce_command(spec: SweepSpec) -> str:
    length = f"--episodes {spec.episodes}" if spec.episodes is not None else f"--minutes {spec.minutes:g}"
    seeds = spec.seeds
    contiguous = list(seeds) == list(range(seeds[0], seeds[0] + len(seeds)))
    seed_part = f"--seeds {len(seeds)} --first-seed {seeds[0]}" if contiguous else f"(seeds {list(seeds)})"
    return (f"rig experiment --groups {','.join(g.name for g in spec.groups)} {seed_part} {length} "
            f"--condition {spec.condition} --via {spec.via} --out DIR")


def package_versions() -> Dict[str, str]:
    from importlib import metadata

    out = {}
    for dist in ("dishbrain-rig", "numpy", "scipy", "matplotlib", "mcap", "mcap-ros2-support", "ros-jazzy-rclpy",
                 "dask", "distributed"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def git_state() -> dict:
    """The commit and whether the simulation's files differ from it (a dirty tree is reproducible only with
    the fingerprint)."""
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10).stdout.strip() or None
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", *SIM_SOURCES],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return {"commit": commit, "simulation_files_modified": bool(dirty)}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "simulation_files_modified": None}


# ---------------------------------------------------------------------------------------------- reading back


def read_table(path: Path) -> List[dict]:
    """A tidy CSV back as dicts of ints / floats / strings (no pandas needed)."""
    with open(path, newline="") as f:
        return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(f)]


def _parse(v: str):
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return v
