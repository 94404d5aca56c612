"""What the benchmarks read from /proc (Linux): a process's memory, the CPU model and the load they ran under."""
from pathlib import Path
from typing import Optional


def rss_mb(pid: int) -> Optional[float]:
    """The process's resident set size (VmRSS) in MB, or None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def cpu_model() -> str:
    """The CPU's model name, which every figure in docs/ names (machines of one kind differ up to 2x)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def loadavg() -> str:
    """The 1-, 5- and 15-minute load averages: a busy machine makes every wall-clock and CPU figure worse."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"
