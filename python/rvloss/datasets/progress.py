"""A small progress bar on stderr: frames done, frames per second, time left."""

from __future__ import annotations

import math
import sys
import time


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    s = round(seconds)
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """``update(n)`` counts frames; ``message(text)`` prints a line above the bar. On a
    terminal the bar is redrawn in place (at most 10 times a second); otherwise (a log file)
    one line is written every ``log_interval`` seconds and at the end. ``quiet``: no bar, but
    messages are still printed."""

    def __init__(
        self,
        total: int,
        label: str,
        *,
        quiet: bool = False,
        stream=None,
        log_interval: float = 30.0,
    ):
        self.total = total
        self.label = label
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.log_interval = log_interval
        self.done = 0
        self.failed = 0
        self.start = time.monotonic()
        self._last_draw = float("-inf")
        self._drawn = False

    def rate(self) -> float:
        elapsed = time.monotonic() - self.start
        return self.done / elapsed if elapsed > 0 and self.done else 0.0

    def line(self) -> str:
        rate = self.rate()
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        width = 24
        fill = int(width * self.done / self.total) if self.total else width
        bar = "#" * fill + "." * (width - fill)
        failed = f", {self.failed} failed" if self.failed else ""
        return (
            f"{self.label} [{bar}] {self.done}/{self.total} frames ({pct:3.0f}%{failed}) "
            f"{rate:.2f} frames/s, {_clock(time.monotonic() - self.start)} elapsed, "
            f"{_clock(left)} left"
        )

    def _draw(self, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        if self.tty:
            if force or now - self._last_draw >= 0.1:
                self.stream.write("\r\033[K" + self.line())
                self.stream.flush()
                self._drawn = True
                self._last_draw = now
        elif force or now - self._last_draw >= self.log_interval:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self._last_draw = now

    def update(self, n: int = 1, failed: int = 0) -> None:
        self.done += n
        self.failed += failed
        self._draw()

    def refresh(self) -> None:
        self._draw()

    def message(self, text: str) -> None:
        if self.tty and self._drawn:
            self.stream.write("\r\033[K")
        self.stream.write(text + "\n")
        self.stream.flush()
        if self.tty and self._drawn:
            self._draw(force=True)

    def close(self) -> None:
        if self.quiet:
            return
        self._draw(force=True)
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
