"""The CLI as a user meets it: bad arguments say what is wrong; in-process runs write their outputs."""
import json
import os
import re
import signal
import subprocess
import time

import pytest

from helpers import RIG, ROOT, rig, rig_main
from rig.commands import COMMANDS


@pytest.mark.parametrize("args, message", [
    (["run", "--episodes", "0"], "must be >= 1"),
    (["run", "--episodes", "ten"], "is not a whole number"),
    (["run", "--minutes", "-3"], "must be > 0"),
    (["run", "--agent", "oracle"], "invalid choice: 'oracle'"),
    (["run", "--condition", "loud"], "invalid choice: 'loud'"),
    (["run", "--agent", "cfl", "--horizon", "3"], "--horizon is for --agent dp"),
    (["run", "--episodes", "3", "--minutes", "2"], "not allowed with argument"),
    (["run", "--agent-param", "precision"], "is not KEY=VALUE"),
    (["run", "--agent", "cfl", "--agent-param", "memroy=3", "--in-process"], "has no parameter 'memroy'"),
    (["run", "--agent", "cfl", "--agent-param", "memory=three", "--in-process"], "must be of type int"),
    (["run", "--agent", "cfl", "--agent-param", "gamma_clip=1", "--in-process"], "is the switch gamma_update=clip"),
    (["run", "--agent", "dp", "--agent-param", "replan=often", "--in-process"], "replan must be"),
    (["run", "--max-amplitude-mv", "10000", "--in-process"], "max_amplitude_mv must be a finite number in"),
    (["run", "--max-rate-hz", "inf", "--in-process"], "max_rate_hz must be a finite number in"),
    (["run", "--domain-id", "500"], "must be a ROS_DOMAIN_ID in 0..232"),
    (["run", "--in-process", "--out", "/proc/no-such-place/run"], "cannot write to --out"),
])
def test_bad_arguments_get_a_clear_error(args, message):
    r = rig_main(*args)  # in this process: each error comes before anything starts (rig() tests the real exit)
    assert r.returncode != 0
    assert message in r.stderr + r.stdout


def test_analyze_refuses_a_file_that_is_not_an_mcap(tmp_path):
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("not a log")
    r = rig("analyze", str(bogus))
    assert r.returncode != 0 and "cannot read" in r.stderr


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_in_process_run_writes_the_session_outputs(tmp_path):
    r = rig("run", "--in-process", "--episodes", "5", "--seed", "3", "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr
    assert "COMPLETE" in r.stdout and "window (min)" in r.stdout
    report = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert report["metrics"]["episodes"] == 5 and report["via"] == "in-process"
    assert (tmp_path / "s" / "episodes.csv").read_text().count("\n") == 6


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_help_explains_every_command():
    for command in COMMANDS:
        r = rig(command, "--help")
        assert r.returncode == 0 and f"usage: rig {command}" in r.stdout
    info = rig("info")
    assert "/paddle/cmd" in info.stdout and "geometry_msgs/msg/TwistStamped" in info.stdout


def test_the_synopsis_lists_every_command_and_every_agent():
    from agent_node.agents import AGENTS

    r = rig("--help")
    assert r.returncode == 0
    synopsis = [line.split() for line in r.stdout.splitlines() if line.startswith("    rig ")]
    assert [words[1] for words in synopsis] == list(COMMANDS)
    assert "{" + ",".join(COMMANDS) + "}" in r.stdout  # the placeholder names them all, in the same order
    agents = re.search(r"rig run .*\[--agent ([\w|-]+)\]", r.stdout).group(1).split("|")
    assert sorted(agents) == sorted(set(AGENTS) | {"cl", "external"})


def test_the_startup_timeout_help_says_each_default():
    r = rig("run", "--help", env=dict(os.environ, COLUMNS="400"))
    line = next(line for line in r.stdout.splitlines() if line.strip().startswith("--startup-timeout"))
    assert "(default 30; 60 with --agent cl; 120 with --agent external)" in line, line


@pytest.mark.parametrize("command", ["analyze", "replay", "animate"])
def test_a_log_that_does_not_exist_gets_one_line(tmp_path, command):
    r = rig(command, tmp_path / "does-not-exist")
    assert r.returncode == 1
    assert r.stderr.splitlines() == [f"rig {command}: error: {tmp_path / 'does-not-exist'} does not exist"]


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_an_ignored_sigint_stays_ignored_in_rig_run(tmp_path):
    """A background job (`cmd &` without job control) starts with SIGINT ignored: a Ctrl-C meant for the
    foreground must not stop it. SIGINT is sent once the session has started (its folder is made first)."""
    out = tmp_path / "s"
    proc = subprocess.Popen([*RIG, "run", "--in-process", "--agent", "cfl", "--minutes", "30", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 300
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    assert "COMPLETE" in stdout


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_a_leased_domain_gets_one_line(tmp_path):
    from rig_interfaces.dds import lease_domain

    with lease_domain() as lease:
        r = rig("run", "--domain-id", str(lease.domain_id), "--episodes", "1", "--out", str(tmp_path / "x"))
    assert r.returncode != 0 and "is in use by another run" in r.stderr and "Traceback" not in r.stderr
    info = rig("info")
    assert "/paddle/cmd" in info.stdout and "geometry_msgs/msg/TwistStamped" in info.stdout




@pytest.mark.parametrize("extra, says", [
    (["--stall-timeout", "0"], "argument --stall-timeout: must be > 0, got 0.0"),
    (["--stall-timeout", "soon"], "argument --stall-timeout: 'soon' is not a number"),
    (["--stall-timeout", "5"], "--stall-timeout 5 must exceed --lockstep-timeout (10 s)"),
    (["--stall-timeout", "9", "--lockstep-timeout", "2", "--realtime"], "must exceed the post-miss wait"),
    (["--stall-timeout", "30", "--in-process"], "--stall-timeout watches the graph's node processes"),
])
def test_a_stall_timeout_no_session_could_keep_gets_one_line(tmp_path, extra, says):
    """Refused before any node starts (and before --out is made), in one error line (argparse's own refusals of a
    value that is no positive number come after its usage lines, as for every option)."""
    r = rig("run", *extra, "--out", tmp_path / "s", timeout=120)
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("rig run: error: ")]
    assert r.returncode != 0 and len(errors) == 1 and says in errors[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "s").exists()
