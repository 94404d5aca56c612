"""The sweep: groups, cache (skip, resume, corrupt entry), failure isolation, parallel == serial == Dask == graph."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agent_node.agents.maths import nte
from experiment import cache
from experiment.cache import cache_path, source_fingerprint
from experiment.executors import run_sweep
from experiment.spec import (DP_SWEEP_AUDIT, DP_SWEEP_REPLAN, Group, SweepError, SweepSpec, parse_group, parse_groups,
                             spec_from_preset)
from experiment.tables import read_table
from rig.loop import run_session
from rig_interfaces.config import SessionConfig

from helpers import rig, rig_process

EPISODES = 8
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def spec(groups="random,CFL-2", seeds=(0, 1), episodes=EPISODES, **kw):
    return SweepSpec(groups=parse_groups(groups) if isinstance(groups, str) else groups, seeds=tuple(seeds),
                     episodes=episodes, **kw)


def tables(d):
    return {name: (d / name).read_bytes() for name in ("rallies.csv", "diagnostics.csv")}


def counting():
    calls = []
    return calls, (lambda task, payload: calls.append((task.group.name, task.seed)))


def refusing_cfl(cfg):
    """A runner whose CFL sessions all fail, as a broken agent would; the others are played as usual. Module
    level, so it pickles for the process pool."""
    if cfg.agent == "cfl":
        raise RuntimeError(f"refused: memory {cfg.agent_params.get('memory', 1)}")
    return run_session(cfg)


def test_groups_and_presets():
    assert parse_group("AIF-1") == Group("AIF-1", "aif", {})
    assert parse_group("dp-5") == Group("DP-5", "dp", {"horizon": 5, "replan": DP_SWEEP_REPLAN,
                                                        "audit": DP_SWEEP_AUDIT})
    assert parse_group("DP-5", dp_replan="change").params["replan"] == "change"
    assert parse_group("DP-5", dp_replan="outcome + 8", dp_audit=0).params == {"horizon": 5, "replan": "outcome+8"}
    for bad in ("often", "outcome+0", "outcome+", "change+2"):
        with pytest.raises(SweepError, match="replan must be"):
            parse_group("DP-5", dp_replan=bad)
    with pytest.raises(SweepError, match="dp_audit"):
        parse_group("DP-5", dp_audit=-1)
    assert parse_group("CFL-32") == Group("CFL-32", "cfl", {"memory": 32})
    with pytest.raises(SweepError, match="valid groups: random, AIF-1, DP-2"):
        parse_group("CFL-x")
    with pytest.raises(SweepError, match="twice"):
        parse_groups("random,random")
    paper = spec_from_preset("paper")
    assert len(paper.groups) == 13 and paper.seeds == tuple(range(100)) and paper.episodes == 70
    assert spec_from_preset("quick").seeds == tuple(range(10))
    assert spec_from_preset("quick", minutes=20).episodes is None
    with pytest.raises(SweepError, match="valid presets"):
        spec_from_preset("huge")


def test_presets_are_one_registry_the_cli_offers():
    """Each module registers its own presets (spec: paper, quick and planning; the ablation and the culture their own) and `rig experiment`
    offers exactly the registered ones, each with its line of help."""
    from experiment.spec import PRESETS, Preset, register_preset

    assert list(PRESETS)[:2] == ["paper", "quick"]
    with pytest.raises(ValueError, match="registered twice"):
        register_preset(Preset("quick", ("random",), seeds=1, episodes=1, about="again"))
    assert PRESETS["quick"].seeds == 10  # the first registration stands
    r = subprocess.run([sys.executable, "-m", "rig.cli", "experiment", "--help"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    help_text = " ".join(r.stdout.split())
    assert "{ablation,culture,paper,planning,quick}" in help_text
    assert "ablation: the paper's claims" in help_text and "quick: the same 13 groups x 10 seeds" in help_text
    assert "planning: NOT the paper's" in help_text and "culture: issue 20" in help_text


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_tables_are_the_sessions(tmp_path):
    s = spec()
    run_sweep(s, tmp_path, run_session, jobs=1)
    rallies = read_table(tmp_path / "rallies.csv")
    for g in s.groups:
        for seed in s.seeds:
            ref = run_session(SessionConfig(seed=seed, agent=g.agent, agent_params=g.params, episodes=EPISODES))
            rows = [r for r in rallies if r["group"] == g.name and r["seed"] == seed]
            assert [(r["episode"], r["start_tick"], r["end_tick"], r["hits"]) for r in rows] == \
                   [(e.episode, e.start_tick, e.end_tick, e.hits) for e in ref.episodes]
            assert [r["start_min"] for r in rows] == [e.start_s / 60 for e in ref.episodes]
            assert [r["paper_start_min"] for r in rows] == [i * 20 / EPISODES for i in range(EPISODES)]
            assert [r["ace"] for r in rows] == [int(e.ace) for e in ref.episodes]
            assert [r["long"] for r in rows] == [int(e.long) for e in ref.episodes]
    diags = [r for r in read_table(tmp_path / "diagnostics.csv") if r["group"] == "CFL-2" and r["seed"] == 1]
    ref = run_session(SessionConfig(seed=1, agent="cfl", agent_params={"memory": 2}, episodes=EPISODES))
    assert [r["gamma"] for r in diags] == [d["gamma"] for d in ref.diagnostics]
    top = max(d["te_cl"] for d in ref.diagnostics)
    assert [r["nte_cl"] for r in diags] == pytest.approx([d["te_cl"] / top for d in ref.diagnostics])
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["seeds"] == [0, 1] and cfg["episodes"] == EPISODES and cfg["versions"]["numpy"]
    assert {g["name"] for g in cfg["groups"]} == {"random", "CFL-2"} and cfg["python"] and "git" in cfg


def test_second_run_computes_nothing_and_gives_identical_tables(tmp_path):
    s = spec()
    calls, cb = counting()
    first = run_sweep(s, tmp_path, run_session, jobs=1, on_session=cb)
    assert first.computed == 4 and len(calls) == 4
    before = tables(tmp_path)
    calls.clear()
    second = run_sweep(s, tmp_path, run_session, jobs=1, on_session=cb)
    assert (second.computed, second.cached, calls) == (0, 4, [])
    assert tables(tmp_path) == before


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_resume_after_a_partial_run_and_a_torn_entry(tmp_path):
    run_sweep(spec(seeds=(0, 1)), tmp_path / "a", run_session, jobs=1)
    # a killed writer can leave only a stray temp file (the rename never happened): not an entry
    key = json.loads((tmp_path / "a" / "config.json").read_text())["groups"][0]["cache_key"]
    (cache_path(tmp_path / "a", key, 0).parent / ".2.json.123.tmp").write_text('{"key": "')
    # and a corrupt entry (e.g. disk trouble) is recomputed, not trusted
    cache_path(tmp_path / "a", key, 1).write_text("{not json")
    calls, cb = counting()
    res = run_sweep(spec(seeds=(0, 1, 2, 3)), tmp_path / "a", run_session, jobs=1, on_session=cb)
    assert sorted(calls) == [("CFL-2", 2), ("CFL-2", 3), ("random", 1), ("random", 2), ("random", 3)]
    assert res.cached == 3
    run_sweep(spec(seeds=(0, 1, 2, 3)), tmp_path / "b", run_session, jobs=1)
    assert tables(tmp_path / "a") == tables(tmp_path / "b")


def test_a_ctrl_c_in_the_middle_of_a_cache_write_loses_no_finished_session(tmp_path, monkeypatch):
    """The interrupt lands while the second session's entry is being written (as a busy machine's fsync can make
    it): that entry is still written whole, and the count the user is told is what the cache holds."""
    from experiment import executors
    from experiment.executors import SweepInterrupted

    real_write, writes = executors.write_atomic, []

    def write_then_interrupt(path, text):
        writes.append(path)
        if len(writes) == 2:  # the second entry: Ctrl-C before any byte of it reached the disk
            raise KeyboardInterrupt
        real_write(path, text)
    monkeypatch.setattr(executors, "write_atomic", write_then_interrupt)
    with pytest.raises(SweepInterrupted) as stop:
        run_sweep(spec(seeds=(0, 1, 2)), tmp_path, run_session, jobs=1)
    entries = sorted(tmp_path.glob("cache/*/*.json"))
    assert len(entries) == 2 and stop.value.kept == 2 and stop.value.not_run == 4
    assert {e.name for e in entries} == {p.name for p in writes[:2]}
    assert all(cache.read_cache(e, e.parent.name) is not None for e in entries)


def test_a_bad_group_is_refused_before_anything_runs(tmp_path):
    bad = Group("CFL-bad", "cfl", {"memory": 0})  # memory must be >= 1: the agent refuses it
    s = SweepSpec(groups=(bad,) + parse_groups("random"), seeds=(0, 1), episodes=EPISODES)
    calls, cb = counting()
    with pytest.raises(SweepError, match="CFL-bad"):
        run_sweep(s, tmp_path, run_session, jobs=1, on_session=cb)
    with pytest.raises(SweepError, match="CFL-bad"):  # SessionConfig refuses it too, whatever validate says
        run_sweep(s, tmp_path, run_session, jobs=1, validate=False, on_session=cb)
    assert calls == [] and not (tmp_path / "rallies.csv").exists()


def test_a_runner_that_cannot_reach_workers_is_refused(tmp_path):
    with pytest.raises(SweepError, match="cannot be sent to worker processes"):
        run_sweep(spec(), tmp_path, lambda cfg: run_session(cfg), jobs=2)


def test_a_failing_session_is_recorded_and_the_others_complete(tmp_path):
    s = spec(groups="CFL-2,random")
    res = run_sweep(s, tmp_path, refusing_cfl, jobs=2)
    assert res.computed == 2 and len(res.failures) == 2
    fails = read_table(tmp_path / "failures.csv")
    assert sorted((f["group"], f["seed"]) for f in fails) == [("CFL-2", 0), ("CFL-2", 1)]
    assert all(f["error"] == "RuntimeError: refused: memory 2" for f in fails)
    assert all(json.loads(f["config"])["agent_params"] == {"memory": 2} for f in fails)
    sessions = read_table(tmp_path / "sessions.csv")
    assert {(r["group"], r["status"]) for r in sessions} == {("CFL-2", "failed"), ("random", "ok")}
    assert {r["group"] for r in read_table(tmp_path / "rallies.csv")} == {"random"}
    # failures are not cached: a rerun tries them again
    again = run_sweep(s, tmp_path, refusing_cfl, jobs=1)
    assert again.cached == 2 and len(again.failures) == 2


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_parallel_equals_serial(tmp_path):
    s = spec(groups="random,CFL-4,AIF-1", seeds=(3, 4, 5))
    run_sweep(s, tmp_path / "serial", run_session, jobs=1)
    res = run_sweep(s, tmp_path / "pool", run_session, jobs=2)
    assert res.computed == 9
    assert tables(tmp_path / "serial") == tables(tmp_path / "pool")


def test_nte_is_max_normalised_and_nan_when_undefined(tmp_path):
    out = nte([2.0, 4.0, math.nan, 1.0])
    assert list(out[:2]) == [0.5, 1.0] and math.isnan(out[2]) and out[3] == 0.25
    # the one rule (agent_node.agents.maths.nte): max TE <= 0 or no finite TE -> NTE undefined, NaN everywhere
    assert all(math.isnan(v) for v in nte([math.nan, math.nan]))
    assert all(math.isnan(v) for v in nte([0.0, 0.0, math.nan]))
    # and the tables use that very function: a sweep's NTE columns are nte() of its TE columns
    run_sweep(spec(groups="CFL-2,random", seeds=(0,)), tmp_path, run_session, jobs=1)
    rows = read_table(tmp_path / "diagnostics.csv")
    for g in ("CFL-2", "random"):
        mine = [r for r in rows if r["group"] == g]
        for k in ("te_b", "te_c", "te_cl"):
            expected = nte([r[k] for r in mine])
            got = [r[f"n{k}"] for r in mine]
            assert got == pytest.approx(list(expected), nan_ok=True)
    assert all(math.isnan(r["nte_b"]) for r in rows if r["group"] == "CFL-2")  # CFL has no B: TE NaN


def test_fingerprint_covers_the_outcome_files_and_skips_missing_ones(tmp_path, monkeypatch):
    for rel in ("a/core.py", "a/pkg/x.py", "b.xml"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(rel)
    monkeypatch.setattr(cache, "ROOT", tmp_path)
    monkeypatch.setattr(cache, "SIM_SOURCES", ("a/core.py", "a/pkg", "not/yet/there.py"))
    monkeypatch.setattr(cache, "GRAPH_SOURCES", ("b.xml",))
    base, graph = source_fingerprint(), source_fingerprint("graph")
    assert base != graph
    (tmp_path / "a/pkg/x.py").write_text("edited")
    assert source_fingerprint() != base
    (tmp_path / "a/unlisted.py").write_text("not part of the outcome")
    (tmp_path / "a/pkg/x.py").write_text("a/pkg/x.py")
    assert source_fingerprint() == base


def test_fingerprint_names_the_layout():
    listed = cache.SIM_SOURCES + cache.GRAPH_SOURCES
    assert all(not os.path.isabs(p) for p in listed)
    for core in ("pong_game_node/game.py", "stim_encoder/encoding.py", "agent_node/decoding.py",
                 "agent_node/agents", "rig_interfaces/config.py", "rig_interfaces/seeding.py", "rig/loop.py"):
        assert core in cache.SIM_SOURCES and os.path.exists(os.path.join(ROOT, core))


def test_the_experiment_imports_neither_rig_nor_rclpy():
    # in a fresh interpreter: this one has imported rig already
    code = ("import importlib, pkgutil, sys, experiment\n"
            "for m in pkgutil.iter_modules(experiment.__path__):\n"
            "    importlib.import_module('experiment.' + m.name)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rig', 'rclpy'))\n"
            "print(bad); sys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def _private_network():
    with open("/proc/net/dev") as f:
        return {line.split(":")[0].strip() for line in f.readlines()[2:]} <= {"lo"}


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_tables(tmp_path):
    distributed = pytest.importorskip("distributed", reason="Dask is an optional extra: pip install '.[cluster]'")
    if not _private_network():
        pytest.skip("the Dask cluster opens sockets: run inside a private network namespace (unshare -n)")
    s = spec(groups="random,CFL-3", seeds=(0, 1, 2))
    run_sweep(s, tmp_path / "serial", run_session, jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, protocol="tcp") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = run_sweep(s, tmp_path / "dask", run_session, scheduler=cluster.scheduler_address)
    assert res.computed == 6 and not res.failures
    assert tables(tmp_path / "serial") == tables(tmp_path / "dask")


def test_dask_unreachable_scheduler_is_a_clear_error(tmp_path):
    pytest.importorskip("distributed")
    if not _private_network():
        pytest.skip("opens a socket: run inside a private network namespace (unshare -n)")
    with pytest.raises(SweepError, match="cannot reach the Dask scheduler"):
        run_sweep(spec(seeds=(0,)), tmp_path, run_session, scheduler="tcp://127.0.0.1:9")


@pytest.mark.slow
@pytest.mark.graph
@pytest.mark.usefixtures("graph_ok")
def test_graph_sessions_equal_in_process(tmp_path):
    from rig.session import GraphRunner

    s_graph = spec(groups="CFL-2", seeds=(0, 1), episodes=5, via="graph")
    res = run_sweep(s_graph, tmp_path / "graph", GraphRunner(tmp_path / "graph" / "graph"), jobs=1)
    assert res.computed == 2 and not res.failures, res.failures
    run_sweep(spec(groups="CFL-2", seeds=(0, 1), episodes=5), tmp_path / "inproc", run_session, jobs=1)
    assert tables(tmp_path / "graph") == tables(tmp_path / "inproc")


@pytest.mark.slow
def test_ctrl_c_keeps_finished_sessions_and_a_rerun_resumes(tmp_path):
    import signal
    import time

    args = ["experiment", "--out", tmp_path, "--groups", "random,CFL-1", "--seeds", "40", "--episodes", "30",
            "--jobs", "2", "--no-progress"]
    proc = rig_process(*args, start_new_session=True, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(tmp_path.glob("cache/*/*.json"))) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, (out, err)
    assert "resume" in err
    done = len(list(tmp_path.glob("cache/*/*.json")))
    assert 3 <= done < 80
    rerun = rig(*args, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{80 - done} computed, {done} from cache, 0 failed" in rerun.stdout


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_tables_come_as_parquet_too_with_the_same_rows(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    run_sweep(spec(), tmp_path, runner=run_session, jobs=1)
    for name in ("rallies", "diagnostics", "sessions"):
        csv_rows = read_table(tmp_path / f"{name}.csv")
        table = pq.read_table(tmp_path / f"{name}.parquet").to_pylist()
        assert len(table) == len(csv_rows) > 0
        assert [r["seed"] for r in table] == [r["seed"] for r in csv_rows]
    rallies = pq.read_table(tmp_path / "rallies.parquet").to_pylist()
    assert [r["hits"] for r in rallies] == [r["hits"] for r in read_table(tmp_path / "rallies.csv")]


def _children(pid: int) -> dict:
    """{child pid: its start time in clock ticks} of every live process whose parent is `pid`, from /proc."""
    kids = {}
    for d in Path("/proc").iterdir():
        stat = _stat(d.name) if d.name.isdigit() else None
        if stat and int(stat[1]) == pid:
            kids[int(d.name)] = stat[19]
    return kids


def _stat(pid) -> list:
    """/proc/PID/stat's fields after the command name (state, ppid, ...), or [] if that process is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return []
    return text[text.rindex(")") + 2:].split()


def _still_running(pid: int, started: str) -> bool:
    # the same process (not a reused pid) and not a zombie waiting to be reaped
    stat = _stat(pid)
    return bool(stat) and stat[19] == started and stat[0] != "Z"


@pytest.mark.slow
@pytest.mark.parametrize("whom", ["process group", "sweep process"])
def test_ctrl_c_stops_the_pool_workers_and_keeps_only_whole_sessions(tmp_path, whom):
    """Ctrl-C from a terminal (the whole group) or a SIGINT to the sweep alone: its workers end at once, in the
    middle of their sessions and with more queued, and the cache holds the finished sessions, each whole."""
    import signal
    import time

    from experiment.cache import read_cache

    args = ["experiment", "--out", tmp_path, "--groups", "random,CFL-1", "--seeds", "20", "--episodes", "40",
            "--jobs", "2", "--no-progress"]
    proc = rig_process(*args, start_new_session=True, stderr=subprocess.PIPE)
    deadline, workers = time.monotonic() + 300, {}
    while time.monotonic() < deadline and proc.poll() is None and not list(tmp_path.glob("cache/*/*.json")):
        workers.update(_children(proc.pid))
        time.sleep(0.05)
    workers.update(_children(proc.pid))
    assert proc.poll() is None and len(workers) == 2, workers  # a session cached, 39 more to go
    if whom == "process group":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=300)  # generous: the point is it does not play the queue out
    assert proc.returncode == 130, (out, err)
    lines = [ln for ln in err.splitlines() if ln.startswith("rig experiment:")]
    assert len(lines) == 1 and "interrupted; kept" in lines[0], err
    assert "Traceback" not in err, err
    assert not [pid for pid, t in workers.items() if _still_running(pid, t)], "a worker outlived the sweep"
    entries = list(tmp_path.glob("cache/*/*.json"))
    assert 1 <= len(entries) < 40
    for e in entries:
        entry = read_cache(e, e.parent.name)
        assert entry is not None and entry["seed"] == int(e.stem), e
        assert len(entry["episodes"]) == 40  # a whole session: all its rallies
    assert not list(tmp_path.glob("cache/*/.*.tmp"))  # no half-written entry left behind
    assert f"kept {len(entries)} finished sessions" in lines[0]
