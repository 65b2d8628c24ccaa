"""The launcher's status line."""

from __future__ import annotations

import math
import time
from typing import TextIO

PROGRESS_S = 0.5  # shortest interval between two updates of the line
LOG_LINE_S = 5.0  # stderr is a file, not a terminal: a line this often


class Progress:
    """One status line on stderr: sim time, real-time factor, live robots, messages/s
    (lockstep: published by all nodes, from the manifests; realtime: collected by the
    launcher, which is all it hears of)."""

    def __init__(self, stream: TextIO, total_s: float):
        self.stream, self.total_s = stream, total_s
        self.tty = stream.isatty()
        self.last = 0.0
        self.last_line = 0.0
        self.last_msgs = 0
        self.last_t = time.monotonic()
        self.shown = False

    def due(self) -> bool:
        """Whether an :meth:`update` now would show a line: a loop that wakes many times a tick
        asks this first, rather than count its live robots for the line at every wake-up."""
        return time.monotonic() - self.last >= PROGRESS_S

    def update(self, sim_s: float, wall_s: float, robots: int, of: int, msgs: int, force: bool = False, note: str = "") -> None:
        """``note``: said at the end of the line (the faults in force)."""
        now = time.monotonic()
        if not force and now - self.last < PROGRESS_S:
            return
        if force:  # the last line: the average over the run
            rate = msgs / wall_s if wall_s > 0 else 0.0
        else:
            rate = (msgs - self.last_msgs) / max(now - self.last_t, 1e-9)
        self.last, self.last_t, self.last_msgs = now, now, msgs
        rtf = sim_s / wall_s if wall_s > 0 else 0.0
        line = f"t {sim_s:7.2f}/{self.total_s:g} s  RTF {rtf:5.2f}  robots {robots}/{of}  {rate:8.0f} msg/s"
        if note:
            line += f"  faults: {note}"
        try:
            if self.tty:
                self.stream.write("\r" + line + "\x1b[K")
                self.shown = True
            elif force or now - self.last_line >= LOG_LINE_S:  # a log file: a line every few seconds
                self.stream.write(line + "\n")
                self.last_line = now
            self.stream.flush()
        except (OSError, ValueError):  # stderr closed (a pipe whose reader left): run on
            self.tty, self.last_line = False, math.inf

    def close(self) -> None:
        if self.tty and self.shown:
            self.stream.write("\n")
            self.stream.flush()
