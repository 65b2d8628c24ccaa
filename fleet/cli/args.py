"""What every sub-command shares: the one-line usage error, the parser that raises it,
and argument types."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from fleet import plugins
from fleet import scenario as sc
from fleet.recording.readback import ReadbackError
from fleet.recording.tools import RecorderError
from fleet.runtime import RunError
from fleet.runtime.rundir import make_dir, why_not_made

DEFAULT_SCENARIO = "ch4-flock-30"


class UsageError(Exception):
    """Bad command-line input; reported as one line, exit 2."""


# the errors of the layers below that are reported like a usage error: one line, exit 2
ONE_LINE_ERRORS = (UsageError, sc.ScenarioError, RunError, RecorderError, ReadbackError, plugins.PluginError)


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def number_arg(lo: float, hi: float | None = None, hi_open: bool = False, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in ``[lo, hi]`` (either end open on request)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: '{text}'") from None
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (hi is None or (v < hi if hi_open else v <= hi))
        if not ok:
            low = f"> {lo:g}" if lo_open else f">= {lo:g}"
            rng = low if hi is None else f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
            raise argparse.ArgumentTypeError(f"must be {rng}: '{text}'")
        return v

    return parse


def id_list(text: str) -> list[int]:
    """An argparse type: ids like ``0-9,12``."""
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            out.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad robot id list '{text}' (use e.g. 0-9,12)") from None
    return out


def out_file(text: str) -> Path:
    """An output file (``--json``, ``--summary-json``), checked when the command line is read
    (its directory made if need be), not after the work that fills it."""
    path = Path(text)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot write {text}: {why_not_made(path.parent, exc)}") from None
    if path.is_dir() or not os.access(path.parent, os.W_OK):
        raise argparse.ArgumentTypeError(f"cannot write {text}")
    return path


def out_dir(text: str) -> Path:
    """An output directory (``fleet plot --out``), made when the command line is read."""
    path = Path(text)
    try:
        make_dir(path, "output directory")
    except RunError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return path


def port(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 1 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 1..65535, got {text!r}")
    return n
