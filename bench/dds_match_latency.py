"""How long a new participant's reader takes to be matched with a writer that was on the domain before it.

    unshare -n sh -c 'ip link set lo up; .venv/bin/python bench/dds_match_latency.py [--trials N] [--wait S]
                      [--variants a,b,...]'

Each trial, on a fresh domain: a "foreign" process creates a writer on /probe and stays; WAIT seconds later
(past its initial announcements) a "late" process creates a participant and a reader on /probe and reports
the seconds from its reader's creation to its first matched publisher (rmw's matched count, polled every 5 ms).
An "early" reader, started a moment before the foreign writer, is the control (the recorder's case when it is
up first). Each variant is the rig's loopback profile with its participant's discovery settings changed
(rig_interfaces/fastdds_loopback.xml; docs/rig.md, "A participant already on the domain").
Needs a private network namespace: it starts DDS participants.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig_interfaces.dds import PROFILE, lease_domain, loopback_env  # noqa: E402

# each variant's discovery_config, in place of the shipped profile's if it has one ("fastdds-default": none, so
# Fast DDS 2.14's defaults: lease 20 s, an announcement every 3 s, 5 initial announcements 100 ms apart, which is
# what the shipped profile uses today; "shipped": the profile as it is)
VARIANTS = {
    "fastdds-default": "",
    "shipped": None,
    "announce-1s": "<leaseAnnouncement><sec>1</sec></leaseAnnouncement>",
    "announce-0.5s": "<leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>",
    "announce-0.25s": "<leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>",
    "initial-20x100ms": "<initialAnnouncements><count>20</count><period><sec>0</sec><nanosec>100000000</nanosec>"
                        "</period></initialAnnouncements>",
}

FOREIGN = r"""
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("foreign")
pub = node.create_publisher(String, "/probe", 10)
print("ready %.6f" % time.time(), flush=True)
try:
    while True:
        rclpy.spin_once(node, timeout_sec=0.1)
except Exception:  # terminated (ExternalShutdownException, or a wait set on a shut-down context): over
    pass
"""

READER = r"""
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node(sys.argv[1])
t0 = time.time()
sub = node.create_subscription(String, "/probe", lambda m: None, 10)
print("ready %.6f" % t0, flush=True)
deadline = t0 + float(sys.argv[2])
while sub.get_publisher_count() == 0 and time.time() < deadline:
    rclpy.spin_once(node, timeout_sec=0.005)
print("matched %.6f" % time.time() if sub.get_publisher_count() else "never", flush=True)
"""


def variant_profile(name: str, folder: Path) -> Path:
    """The shipped profile with the variant's discovery_config in place of its own."""
    text = PROFILE.read_text()
    settings = VARIANTS[name]
    if settings is not None:
        text = re.sub(r"\s*<discovery_config>.*?</discovery_config>", "", text, count=1, flags=re.S)
        text = text.replace("<builtin>", f"<builtin>\n          <discovery_config>{settings}</discovery_config>", 1)
    path = folder / f"{name}.xml"
    path.write_text(text)
    return path


def start(code: str, env: dict, *args: str):
    """(the process, the wall time it created its endpoint)."""
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=env, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline().split()
    assert line and line[0] == "ready", "a probe process did not start"
    return proc, float(line[1])


def matched_at(proc: subprocess.Popen) -> float:
    """The wall time the reader first counted a matched publisher; inf if it gave up."""
    line = proc.stdout.readline().split()
    proc.wait(timeout=30)
    return float(line[1]) if line and line[0] == "matched" else float("inf")


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def trial(profile: Path, wait_s: float, limit_s: float) -> tuple:
    """(early reader's latency, late reader's, a second late reader's, the foreign participant's CPU seconds per
    second while it waited alone): latencies in seconds, inf if not matched within limit_s."""
    with lease_domain() as lease:
        env = dict(loopback_env(lease.domain_id, profile=profile), PYTHONPATH=str(ROOT))
        early, _ = start(READER, env, "early", str(limit_s + wait_s + 10))
        foreign, written = start(FOREIGN, env)
        late = twin = None
        try:
            idle0, t_idle0 = cpu_s(foreign.pid), time.time()
            time.sleep(wait_s)  # the foreign writer's initial announcements are over
            cpu = (cpu_s(foreign.pid) - idle0) / (time.time() - t_idle0)  # idle: announcing itself only
            late, created = start(READER, env, "late", str(limit_s))
            twin, created_twin = start(READER, env, "twin", str(limit_s))  # a second late participant
            # the early reader from the writer's creation, the late ones from their own reader's
            return matched_at(early) - written, matched_at(late) - created, matched_at(twin) - created_twin, cpu
        finally:
            for p in (foreign, early, late, twin):
                if p is not None and p.poll() is None:
                    p.terminate()
                    p.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--wait", type=float, default=2.0, help="seconds between the foreign writer and the late reader")
    ap.add_argument("--limit", type=float, default=15.0, help="give up on a match after this many seconds")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.variants.split(","):
            profile = variant_profile(name, Path(tmp))
            early, late, twin, cpu = zip(*(trial(profile, args.wait, args.limit) for _ in range(args.trials)))
            late = late + twin  # two late participants per trial, each timed from its own reader
            fmt = lambda xs: " ".join(f"{x:.2f}" for x in sorted(xs))  # noqa: E731
            print(f"{name}: late reader median {statistics.median(late):.2f} s, max {max(late):.2f} s [{fmt(late)}]"
                  f"; early reader [{fmt(early)}]; the foreign participant idle: {100 * statistics.median(cpu):.2f} % "
                  f"of a core", flush=True)


if __name__ == "__main__":
    main()
