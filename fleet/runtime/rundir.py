"""Run directories and their ``run.json``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from fleet.runtime import RunError


def new_run_dir(name: str, out: Path | None, suffix: str = "") -> Path:
    """``out``, or ``runs/<name>-<timestamp><suffix>/`` (``-2``, ``-3``, ... if that is
    taken), created and absolute; :class:`RunError` if it cannot be."""
    if out is None:
        base = Path("runs") / f"{name or 'run'}-{time.strftime('%Y%m%d-%H%M%S')}{suffix}"
        out, n = base, 1
        while out.exists():
            n += 1
            out = base.with_name(f"{base.name}-{n}")
    return make_dir(out)


def make_dir(out: Path, what: str = "run directory") -> Path:
    """``out`` created (with its parents) and absolute; :class:`RunError` (one line) if it cannot be."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"cannot create the {what} {exc.filename or out}: {why_not_made(out, exc)}") from None
    return out.resolve()


def why_not_made(path: Path, exc: OSError) -> str:
    """Why directory ``path`` could not be made: a file where a directory should be, or the system's word."""
    blocker = next((p for p in (path, *path.parents) if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        return f"{blocker} is a file, not a directory"
    return exc.strerror or str(exc)


def write_run_json(run_dir: Path, info: dict[str, Any]) -> None:
    """``run_dir/run.json``, replaced atomically (tools read it while the run goes on);
    mode 0600: it holds the run's secret."""
    tmp = run_dir / "run.json.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(info, indent=1) + "\n")
    tmp.replace(run_dir / "run.json")


def log_name(node: str) -> str:
    """The log file of a node in its run directory (``robot/3`` -> ``robot-3.log``)."""
    return node.replace("/", "-") + ".log"
