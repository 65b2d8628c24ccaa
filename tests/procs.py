"""Shared by the tests that run launchers as processes: PID checks and in-process references."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from fleet import scenario as sc
from fleet.runtime import auth, inproc
from fleet.runtime import transport as tr
from fleet.wire import messages as m

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = [sys.executable, str(ROOT / "launch.py")]
TICK_S = sc.load("ch4-flock-30").run.tick_s


def running(pid: int) -> bool:
    """True if the process exists and is not a zombie (a zombie is dead, only not reaped yet)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def still_running(pids: Iterable[int], timeout_s: float = 0.0) -> list[int]:
    """The PIDs still running after ``timeout_s``."""
    pids = list(pids)
    deadline = time.monotonic() + timeout_s
    while True:
        alive = [p for p in pids if running(p)]
        if not alive or time.monotonic() >= deadline:
            return alive
        time.sleep(0.05)


def client_of(run_dir: Path, user: str = auth.TOOL, endpoint: str | None = None):  # -> zenoh.Config
    """A client config for a running launcher's router, as ``user`` of its ``auth/``."""
    info = json.loads((run_dir / "run.json").read_text())
    cred = auth.read_credential(auth.credential_path(run_dir, user))
    ca = Path(info["tls_ca"]) if info.get("tls_ca") else None
    return tr.client_config([endpoint or info["endpoint"]], cred, ca)


def inproc_record(robots: int, duration_s: float, inject: dict[int, list[m.Message]] | None = None, **radio: float) -> Any:
    """The record of the in-process run of ch4-flock-30 with these changes."""
    s = sc.load("ch4-flock-30").replace(run={"robots": robots, "duration_s": duration_s}, **({"radio": radio} if radio else {}))
    return inproc.run(s, s.run.seed, inject=inject)[0]


def inproc_sha(robots: int, duration_s: float, inject: dict[int, list[m.Message]] | None = None, **radio: float) -> str:
    """``trajectory_sha256`` of the in-process run of ch4-flock-30 with these changes."""
    return inproc_record(robots, duration_s, inject, **radio).sha256()


def samples(rec: Any, every_s: float) -> list:
    """A record's true ``(x, y, theta)`` every ``every_s`` (as :func:`fleet.runtime.inproc.run_metrics` samples them)."""
    return rec.truth[:: max(1, round(every_s / rec.s.run.tick_s)), :, :3].tolist()


class LauncherProcess:
    """A ``launch.py`` subprocess with stdout and stderr in files."""

    proc: subprocess.Popen[bytes]
    out_path: Path
    err_path: Path

    def wait(self, timeout_s: float = 240.0) -> int:
        return self.proc.wait(timeout=timeout_s)

    def err(self) -> str:
        return self.err_path.read_text()

    def out(self) -> str:
        return self.out_path.read_text()


class Sample:
    """What ``Bus._accept`` reads of a ``zenoh.Sample``: its key, kind, payload and attachment."""

    def __init__(self, key_expr: str, payload: bytes, att: bytes | None, kind: Any = tr._PUT) -> None:
        self.key_expr, self.kind = key_expr, kind
        self.payload = _Bytes(payload)
        self.attachment = None if att is None else _Bytes(att)


class _Bytes:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data
