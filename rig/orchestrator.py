"""Runs one session through the real ROS 2 graph: each node its own process, loopback-only DDS, own domain.

Start order: recorder, encoder, agent, then the game, which waits until every endpoint is matched. On
completion the recorder closes its file by itself after the game's 'end' event; then the encoder and agent are
stopped with SIGINT. A node that dies before the game is done marks the session incomplete: the others are
stopped with SIGINT (the recorder then closes its file properly) and the report says who died and how.
Ctrl-C does the same with the reason 'interrupted'. Children run in their own process group, so a terminal's
Ctrl-C reaches only the orchestrator, which then shuts them down in order.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

from rig_interfaces.dds import PROFILE, lease_domain, loopback_env
from rig.loop import SessionConfig
from rig.progress import ProgressBar

NODES = ("recorder", "stim_encoder", "agent", "pong_game")
MODULES = {"recorder": "recorder.node", "stim_encoder": "stim_encoder.node", "agent": "agent_node.node",
           "pong_game": "pong_game_node.node"}


@dataclass
class GraphResult:
    out_dir: Path
    complete: bool
    reason: str
    exit_codes: Dict[str, Optional[int]]
    wall_s: float
    domain_id: int
    logs: Dict[str, Path] = field(default_factory=dict)


def node_parameters(cfg: SessionConfig, out_dir: Path, mode: str, lockstep_timeout_s: float) -> Dict[str, dict]:
    from agent_node.agents import make_agent

    make_agent(cfg.agent, **cfg.agent_params)  # fail here, with the agent's own message, not in a child
    agent_params = ",".join(f"{k}={v}" for k, v in cfg.agent_params.items())
    common = {"seed": cfg.seed, "tick_s": cfg.tick_s}
    env = cfg.envelope
    return {
        "recorder": {"path": str(out_dir / "session.mcap"), "metadata_json": json.dumps(cfg.to_dict())},
        "stim_encoder": dict(common, condition=cfg.condition, max_amplitude_mv=env.max_amplitude_mv,
                             max_rate_hz=env.max_rate_hz, max_pulse_width_us=env.max_pulse_width_us),
        "agent": dict(common, agent=cfg.agent, agent_params=agent_params),
        "pong_game": dict(common, condition=cfg.condition, episodes=cfg.episodes or 0,
                          minutes=float(cfg.minutes or 0.0), cap_minutes=float(cfg.cap_minutes), mode=mode,
                          lockstep_timeout_s=lockstep_timeout_s,
                          episodes_csv=str(out_dir / "game_episodes.csv")),
    }


def ros_args(params: dict) -> List[str]:
    args = ["--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, str):
            v = json.dumps(v) if (v == "" or any(ch in v for ch in ",: {}[]'\"")) else v
        args += ["-p", f"{k}:={v}"]
    return args


class _Child:
    def __init__(self, name: str, cmd: List[str], env: Dict[str, str], log_path: Path, on_line=None) -> None:
        self.name, self.log_path = name, log_path
        self.log = open(log_path, "w")
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True, text=True)
        self.thread = threading.Thread(target=self._pump, args=(on_line,), daemon=True)
        self.thread.start()

    def _pump(self, on_line) -> None:
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            if on_line:
                on_line(line)

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float) -> Optional[int]:
        """SIGINT, then SIGKILL if it does not exit in time. Returns the exit code."""
        self.signal(signal.SIGINT)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.proc.wait(5)
        self.thread.join(2)
        self.log.close()
        return self.proc.returncode


def run_graph(cfg: SessionConfig, out_dir: Path, mode: str = "lockstep", domain_id: Optional[int] = None,
              progress: Optional[bool] = None, lockstep_timeout_s: float = 10.0, startup_timeout_s: float = 30.0,
              dds_profile: Path = PROFILE, on_started=None, on_progress=None) -> GraphResult:
    """Play one session through the graph and return how it ended. Outputs land in out_dir.

    on_started(pids by node name) is called once all processes are started; on_progress(rallies done) after
    each completed rally (from the game's output thread)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "logs").mkdir(exist_ok=True)
    params = node_parameters(cfg, out_dir, mode, lockstep_timeout_s)
    started = time.monotonic()
    with lease_domain(domain_id) as lease:
        env = loopback_env(lease.domain_id, profile=dds_profile)
        total = cfg.episodes if cfg.episodes else cfg.minutes * 60 / cfg.tick_s
        bar = ProgressBar(total, label=f"{cfg.agent} seed {cfg.seed}",
                          unit="rallies" if cfg.episodes else "ticks", enabled=progress)
        state = {"started": False, "over": False}

        def on_game_line(line: str) -> None:
            if line.startswith("PROGRESS"):
                kv = dict(item.split("=") for item in line.split()[1:])
                bar.update(int(kv["episodes"]) if cfg.episodes else int(kv["tick"]))
                if on_progress:
                    on_progress(int(kv["episodes"]))
            elif "session starts" in line:
                state["started"] = True
            elif "session over" in line:
                state["over"] = True

        children: Dict[str, _Child] = {}
        reason, complete = "", False
        try:
            for name in NODES:
                cmd = [sys.executable, "-m", MODULES[name]] + ros_args(params[name])
                children[name] = _Child(name, cmd, env, out_dir / "logs" / f"{name}.log",
                                        on_game_line if name == "pong_game" else None)
            if on_started:
                on_started({n: ch.proc.pid for n, ch in children.items()})
            game = children["pong_game"]
            while True:
                # after the game's 'end' the recorder closes its file and exits by design: not a death
                dead = [n for n, ch in children.items() if n != "pong_game" and ch.proc.poll() is not None
                        and not (n == "recorder" and state["over"] and ch.proc.returncode == 0)]
                if game.proc.poll() is not None:
                    if game.proc.returncode == 0:
                        complete, reason = True, "completed"
                    else:
                        reason = f"pong_game exited with code {game.proc.returncode} (see {game.log_path})"
                    break
                if dead:
                    reason = "; ".join(f"{n} died with exit code {children[n].proc.returncode} "
                                       f"(see {children[n].log_path})" for n in dead)
                    break
                if not state["started"] and time.monotonic() - started > startup_timeout_s:
                    reason = f"the graph did not connect within {startup_timeout_s:g} s (see {out_dir / 'logs'})"
                    break
                time.sleep(0.05)
        except KeyboardInterrupt:
            reason = "interrupted (Ctrl-C)"
        finally:
            codes = _shut_down(children, complete)
            bar.close()
    return GraphResult(out_dir, complete, reason, codes, time.monotonic() - started, lease.domain_id,
                       {n: ch.log_path for n, ch in children.items()})


def _shut_down(children: Dict[str, _Child], complete: bool) -> Dict[str, Optional[int]]:
    """Game first, then (after a completed session) let the recorder finish on its own, then the rest."""
    codes: Dict[str, Optional[int]] = {}
    if "pong_game" in children:
        codes["pong_game"] = children["pong_game"].stop(10)
    rec = children.get("recorder")
    if rec is not None and complete:
        try:
            rec.proc.wait(15)  # it closes the file by itself shortly after the 'end' event
        except subprocess.TimeoutExpired:
            pass
    for name in ("agent", "stim_encoder", "recorder"):
        if name in children:
            codes[name] = children[name].stop(10)
    return codes
