"""A one-line text progress bar on stderr (no dependency): done / total, rate and time left."""
from __future__ import annotations

import sys
import time
from typing import Optional


class ProgressBar:
    def __init__(self, total: float, label: str = "", unit: str = "", enabled: Optional[bool] = None,
                 stream=None, width: int = 30) -> None:
        self.total, self.label, self.unit, self.width = max(total, 1e-9), label, unit, width
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.start = time.monotonic()
        self.done = 0.0
        self._last_draw = 0.0

    def update(self, done: float, extra: str = "") -> None:
        self.done = done
        now = time.monotonic()
        if self.enabled and (now - self._last_draw > 0.1 or done >= self.total):
            self._last_draw = now
            frac = min(done / self.total, 1.0)
            elapsed = now - self.start
            left = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
            bar = "#" * int(frac * self.width)
            self.stream.write(f"\r{self.label} [{bar:<{self.width}}] {done:g}/{self.total:g} {self.unit} "
                              f"{elapsed:5.1f}s elapsed, ~{left:5.1f}s left {extra}  ")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
