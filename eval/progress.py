"""A status line for long jobs: rewritten in place on a terminal, a plain line now and then in a log."""

from __future__ import annotations

import sys
import time


def bar(fraction: float, width: int = 24) -> str:
    """``[#########---------------]`` for a fraction in [0, 1]."""
    filled = int(round(max(0.0, min(1.0, fraction)) * width))
    return "[" + "#" * filled + "-" * (width - filled) + "]"


def duration(seconds: float) -> str:
    """``1h02m``, ``4m05s`` or ``12s``; ``?`` when unknown."""
    if not seconds < float("inf") or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class ProgressLine:
    """Shows a changing status; on a stream that is not a terminal, writes it at most every ``every`` s."""

    def __init__(self, enabled: bool = True, stream=None, every: float = 30.0):
        self.enabled, self.stream, self.every = enabled, stream or sys.stderr, every
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last_text, self.last_time, self.width = "", -float("inf"), 0
        self.unwritten = False

    def show(self, text: str, force: bool = False) -> None:
        """Replace the status with ``text`` (a log gets it only every ``every`` s unless ``force``)."""
        if not self.enabled:
            return
        self.last_text = text
        if self.tty:
            self.stream.write("\r" + text.ljust(self.width))
            self.width = len(text)
        elif force or time.monotonic() - self.last_time >= self.every:
            self.stream.write(text + "\n")
            self.last_time, self.unwritten = time.monotonic(), False
        else:
            self.unwritten = True
        self.stream.flush()

    def say(self, line: str) -> None:
        """Print a permanent line (above the status on a terminal)."""
        if not self.enabled:
            return
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.width = 0
        self.stream.write(line + "\n")
        if self.tty and self.last_text:
            self.show(self.last_text)
        self.stream.flush()

    def close(self) -> None:
        """Leave the last status on screen (and in a log) and end the line."""
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\n" if self.width else "")
        elif self.unwritten:
            self.stream.write(self.last_text + "\n")
        self.stream.flush()


class Progress:
    """Work done out of a total, with a bar, the rate since start and the ETA, on a ProgressLine.

    The one progress display of every long job (episodes, training steps, properties); ``done``
    may start above zero (a resumed job), and the rate counts only what this run did.
    """

    def __init__(self, total: int, unit: str, done: int = 0, enabled: bool = True, stream=None):
        self.total, self.unit, self.done = total, unit, done
        self.start_time, self.start_done = time.monotonic(), done
        self.line = ProgressLine(enabled, stream)

    def rate(self) -> float:
        """Units per second done by this run so far."""
        elapsed = time.monotonic() - self.start_time
        return (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0

    def update(self, done: int, details: str = "", force: bool = False) -> None:
        """Set the count to ``done`` and redraw (``details`` follows the ETA); forced when all is done."""
        self.done = done
        rate = self.rate()
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        text = f"{bar(done / max(self.total, 1))} {done:,}/{self.total:,} {self.unit}, ETA {duration(eta)}"
        self.line.show(text + (f", {details}" if details else ""), force=force or done >= self.total)

    def say(self, line: str) -> None:
        """Print a permanent line above the status."""
        self.line.say(line)

    def close(self) -> None:
        """End the status line."""
        self.line.close()
