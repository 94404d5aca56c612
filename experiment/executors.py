"""Running a sweep: every (group, seed) not yet cached, by a runner the caller gives, then the tables.

    runner    runner(cfg: SessionConfig) -> result with .episodes (pong_game_node.game.Episode list),
              .diagnostics (one dict per episode), .ticks (int), .refused_frames (int; -1 = unknown).
              rig.loop.run_session is one (in-process); a graph runner is another. The experiment never
              chooses or imports one: it only needs this shape (dependency inversion: the experiment layer
              stays below rig/ and rclpy).
    where     in this process (jobs = 1), a local process pool (jobs > 1) or a Dask cluster (scheduler
              address); the runner must pickle for the last two (a module-level function does).
    failures  an exception in a session becomes a failure row (group, seed, config, error); it is not cached,
              so a rerun tries it again, and the other sessions go on.
    progress  an optional factory progress(total) -> object with update(done, extra='') and close(), e.g.
              functools.partial(rig.progress.ProgressBar, label='sweep', unit='sessions').
    Ctrl-C    raises SweepInterrupted (a KeyboardInterrupt) once the queue is dropped and the workers are
              gone: the sessions that finished are in the cache, whole (only this process writes it, atomically),
              the others were never started or were stopped with their worker and leave nothing behind.
"""
from __future__ import annotations

import json
import os
import pickle
import signal
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, List, Mapping, Optional, Protocol, Sequence

from experiment.cache import cache_key, cache_path, canonical, read_cache, session_payload, source_fingerprint, \
    write_atomic
from experiment.spec import SweepError, SweepSpec, Task, cost_rank
from experiment.tables import write_tables
from pong_game_node.game import Episode
from rig_interfaces.config import CL_AGENT, SessionConfig


class SessionOutcome(Protocol):
    """What a runner returns (rig.loop.SessionResult has these and more)."""

    episodes: Sequence[Episode]
    diagnostics: Sequence[Mapping[str, float]]
    ticks: int
    refused_frames: int


Runner = Callable[[SessionConfig], SessionOutcome]


class Progress(Protocol):
    def update(self, done: float, extra: str = "") -> None: ...

    def close(self) -> None: ...


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a sweep: `kept` sessions finished this run and are cached, `not_run` of its queue were
    dropped (they run on the next invocation); `cached` were in the cache before it started."""

    def __init__(self, kept: int, not_run: int, cached: int):
        super().__init__(f"{kept} sessions finished and cached, {not_run} not run")
        self.kept, self.not_run, self.cached = kept, not_run, cached


@dataclass
class SweepResult:
    out_dir: Path
    computed: int
    cached: int
    failures: List[dict]
    wall_s: float
    sessions: List[dict]  # one row per (group, seed), as in sessions.csv


# ---------------------------------------------------------------------------------------------- one session


def run_one(runner: Runner, cfg: SessionConfig) -> dict:
    """One session -> a cache payload (experiment.cache.session_payload + wall and CPU seconds). Never raises:
    an error is returned as {'error': ...} so a pool or a Dask cluster treats it like any result."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        payload = session_payload(runner(cfg))
    except Exception as exc:  # isolate: the sweep records it and goes on
        return {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - t0}
    payload["wall_s"] = time.perf_counter() - t0
    # CPU seconds of this process: on a shared machine the honest cost (a runner that drives other
    # processes, like a graph session, counts only its own share)
    payload["cpu_s"] = time.process_time() - c0
    return payload


# ---------------------------------------------------------------------------------------------- planning


def plan_tasks(spec: SweepSpec, fingerprint: str) -> List[Task]:
    """Every (group, seed) of the spec, in group then seed order, with its configuration and cache key."""
    tasks = []
    for g in spec.groups:
        for s in spec.seeds:
            try:
                cfg = spec.config(g, s)
            except ValueError as exc:  # SessionConfig refuses what no session could play
                raise SweepError(f"group {g.name}: {exc}") from None
            tasks.append(Task(g, s, cfg, cache_key(cfg, spec.via, fingerprint)))
    return tasks


def validate_groups(spec: SweepSpec) -> None:
    """Build each group's agent once, so a misspelt parameter fails before any session runs."""
    from agent_node.agents import make_agent

    for g in spec.groups:
        if g.agent == CL_AGENT:
            continue  # the bridge's settings: checked by SessionConfig when the tasks are planned
        try:
            make_agent(g.agent, **g.params)
        except ValueError as exc:
            raise SweepError(f"group {g.name}: {exc}") from None


def _check_picklable(runner: Runner) -> None:
    # a runner that cannot travel to a worker would otherwise fail every session, one failure row each
    try:
        pickle.dumps(runner)
    except Exception as exc:
        raise SweepError(f"the runner {runner!r} cannot be sent to worker processes ({type(exc).__name__}: "
                         f"{exc}); give a module-level function or a picklable object, or jobs=1") from None


# ---------------------------------------------------------------------------------------------- the sweep


def run_sweep(spec: SweepSpec, out_dir: Path, runner: Runner, jobs: Optional[int] = None,
              scheduler: Optional[str] = None, progress: Optional[Callable[[int], Progress]] = None,
              validate: bool = True, on_session: Optional[Callable[[Task, dict], None]] = None) -> SweepResult:
    """Run every (group, seed) not yet in the cache with `runner`, then (re)write the tables from the cache.

    jobs: local worker processes (default os.cpu_count(); 1 = in this process, which a runner that must not
    run concurrently, like graph sessions, needs). scheduler: a Dask scheduler address (tcp://host:port)
    instead of local processes. validate: check the groups (and, for workers, that the runner pickles) before
    anything runs. on_session(task, payload) is called in this process after each session."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if jobs < 1:
        raise SweepError(f"jobs must be >= 1, got {jobs}")
    if validate:
        validate_groups(spec)
        if scheduler or jobs > 1:
            _check_picklable(runner)
    t0 = time.monotonic()
    fingerprint = source_fingerprint(spec.via)
    tasks = plan_tasks(spec, fingerprint)
    todo = [t for t in tasks if read_cache(cache_path(out_dir, t.key, t.seed), t.key) is None]
    # slowest first: a long DP session started last would leave the other cores idle at the end
    todo.sort(key=lambda t: (-cost_rank(t.group), t.seed))
    failures: List[dict] = []
    bar = progress(len(todo)) if progress else None
    done = 0

    unwritten: dict = {}  # a finished session's entry while it is being written: a Ctrl-C then cannot lose it

    def store(task: Task, payload: dict) -> None:
        entry = dict(payload, key=task.key, group=task.group.name, seed=task.seed, via=spec.via,
                     config=task.cfg.to_dict())
        path = cache_path(out_dir, task.key, task.seed)
        unwritten[path] = entry
        write_atomic(path, json.dumps(entry, default=str))
        del unwritten[path]

    def finish(task: Task, payload: dict) -> None:
        nonlocal done
        done += 1
        if "error" in payload:
            failures.append({"group": task.group.name, "seed": task.seed, "config": canonical(task.cfg.to_dict()),
                             "error": payload["error"], "traceback": payload.get("traceback", "")})
        else:
            store(task, payload)
        if on_session:
            on_session(task, payload)
        if bar is not None:
            bar.update(done, extra=f"({len(failures)} failed)" if failures else "")

    try:
        if not todo:
            pass
        elif scheduler:
            _run_dask(runner, todo, scheduler, finish)
        elif jobs == 1:
            _run_serial(runner, todo, finish)
        else:
            _run_pool(runner, todo, jobs, finish)
    except KeyboardInterrupt:
        for path, entry in list(unwritten.items()):  # the Ctrl-C came in the middle of its write: finish it
            write_atomic(path, json.dumps(entry, default=str))
        # counted from the cache itself, so the message says exactly what the next run will find
        kept = sum(read_cache(cache_path(out_dir, t.key, t.seed), t.key) is not None for t in todo)
        raise SweepInterrupted(kept=kept, not_run=len(todo) - kept - len(failures),
                               cached=len(tasks) - len(todo)) from None
    finally:
        if bar is not None:
            bar.close()
    wall = time.monotonic() - t0
    sessions = write_tables(spec, tasks, out_dir, failures, fingerprint, computed=len(todo) - len(failures),
                            wall_s=wall)
    return SweepResult(out_dir, len(todo) - len(failures), len(tasks) - len(todo), failures, wall, sessions)


# ---------------------------------------------------------------------------------------------- executors


def _run_serial(runner: Runner, todo: List[Task], finish) -> None:
    for t in todo:
        finish(t, run_one(runner, t.cfg))


def _ignore_sigint() -> None:
    """A worker's initializer: a terminal's Ctrl-C reaches the whole process group, but only the sweep's own
    process acts on it (it stops the workers); a worker that took it would hand back its session as a failure
    and go on to the next one in its queue."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


MANAGER_JOIN_S = 30.0  # a bound only: the pool's manager thread ends within milliseconds once its workers are gone


def _stop_workers(pool) -> None:
    """Drop the pool's queue and end its workers now, mid-session: shutdown(cancel_futures=True) alone cancels
    only what no worker has taken yet, and interpreter exit would still wait for every session already handed
    to a worker (concurrent.futures' call queue holds jobs + 1), a minute or more on a busy machine. A stopped
    session loses nothing: its result was to be written here, by finish(), and never was."""
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14: cancels the queue, ends the workers
    if terminate is not None:
        terminate()
    else:  # the same, by hand, from what shutdown() forgets: the table of workers (pid -> Process) and the
        # manager thread. That thread must be joined here: left running, it closes its wake-up pipe while the
        # interpreter's exit hook writes to it ("Exception ignored ... OSError: [Errno 9] Bad file descriptor",
        # 1 exit in ~20 under load), and a second shutdown() no longer knows the thread to wait for.
        workers = list((getattr(pool, "_processes", None) or {}).values())
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in workers:
            proc.terminate()
        if manager is not None:
            manager.join(MANAGER_JOIN_S)  # prompt: it sees the workers gone, fails what was queued, and ends
    pool.shutdown(wait=True)  # reaps the terminated workers


def _run_pool(runner: Runner, todo: List[Task], jobs: int, finish) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), initializer=_ignore_sigint)
    try:
        futures = {pool.submit(run_one, runner, t.cfg): t for t in todo}
        for fut in as_completed(futures):
            finish(futures[fut], _result_or_error(fut))
    except BaseException:
        # Ctrl-C or a failing callback: end the workers instead of letting them play the queue to its end
        # (what the context manager's shutdown(wait=True) would do); finished sessions are already cached
        _stop_workers(pool)
        raise
    pool.shutdown()


def _run_dask(runner: Runner, todo: List[Task], scheduler: str, finish) -> None:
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
    futures = {}
    try:
        # pure=False: a session is cheap to name but must run even if an identical key was seen before
        futures = {client.submit(run_one, runner, t.cfg, key=f"session-{t.key}-{t.group.name}-{t.seed}",
                                 pure=False): t for t in todo}
        for fut in as_completed(list(futures)):
            finish(futures[fut], _result_or_error(fut))
    except BaseException:
        client.cancel(list(futures))  # Ctrl-C: the cluster drops this sweep's queued and running sessions
        raise
    finally:
        client.close()


def _result_or_error(fut) -> dict:
    """A future's payload; a worker that died (not an exception inside the session) is a failure too."""
    try:
        return fut.result()
    except Exception as exc:
        return {"error": f"worker failed: {type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
