"""Node processes: starting them (forked or fresh interpreters), supervising their exit,
stopping them, and what the launcher and the connecting side of a split run share."""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fleet import plugins
from fleet.runtime import RunError, host

log = logging.getLogger("fleet.runtime.children")

EXIT_TIMEOUT_S = 5.0  # end of run: how long a node process may take to exit before SIGTERM
TERM_GRACE_S = 3.0  # then this long after SIGTERM before SIGKILL
KILL_GRACE_S = 5.0  # and this long after SIGKILL to reap it
SPAWN_METHODS = ("fork", "exec")
WORKING_WAIT_FACTOR = 10  # end of run: a child still using CPU waits at most this many exit timeouts
WORKING_CPU_S = 0.05  # CPU seconds used during an exit timeout that count as still working (an idle process uses ~0)


def say(text: str) -> None:
    """A line for the user on stderr (never fails: stderr may be a pipe whose reader left)."""
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


# ----------------------------------------------------------------------------- children


@dataclass
class Child:
    kind: str
    index: int
    nid: int
    name: str
    log_path: Path
    popen: Any = None  # subprocess.Popen or Forked
    ready: bool = False
    finished: bool = False  # sent its final Done
    crashed: bool = False
    exit_code: int | None = None
    gone_at: float | None = None  # its liveliness token vanished
    remote: bool = False  # run by a connecting side on another host (no process here: popen is None)
    vehicle: bool = False  # one of the fleet's vehicles (a robot; index = robot id)

    present: bool = False  # its liveliness token is up
    frozen: bool = False  # stopped by the fault schedule (SIGSTOP) until its freeze ends
    hung: bool = False  # dropped from the lockstep barrier for missing run.hang_timeout_s
    catching_up: bool = False  # hung, reporting again, not yet at the tick in flight
    restarts: int = 0  # fresh processes started by the fault schedule
    killed_at: int = 0  # the tick the fault schedule killed it at
    hung_drops: int = 0  # times the lockstep clock went on without it (run.hang_timeout_s)
    process_faults: bool = False  # kill, restart and freeze act on its process (its kind says)

    in_barrier: bool = True  # the lockstep clock waits for it (its kind says)
    exit_timeout_s: float = EXIT_TIMEOUT_S  # how long it may take to exit at the end (its kind says)

    def exited(self) -> bool:
        """Its process has exited (a remote node: its liveliness token is gone)."""
        return self.gone_at is not None if self.popen is None else self.popen.poll() is not None


class Gate:
    """Shut while the launcher forks its nodes, opened once its router listens: a forked node
    waits on it (a pipe's read end, at EOF when the launcher closes the write end) instead of
    retrying ``zenoh.open``. A failed open costs ~1.4 ms of CPU; 100 nodes retrying every 50 ms
    while the others were still being forked took the CPU the forking needed."""

    def __init__(self) -> None:
        self.r, self.w = os.pipe()

    def open(self) -> None:
        """Let every node through (and any forked later: they find it open). Idempotent."""
        if self.w >= 0:
            os.close(self.w)
            self.w = -1

    def close(self) -> None:
        self.open()
        if self.r >= 0:
            os.close(self.r)
            self.r = -1

    def wait(self) -> None:
        """In a forked node: drop its copy of the write end, then wait until the launcher opens it."""
        if self.w >= 0:
            os.close(self.w)
        while os.read(self.r, 1):
            pass
        os.close(self.r)


class Forked:
    """A child forked from the launcher, with the part of ``Popen``'s interface we use."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                self.returncode = -1
                return self.returncode
            if pid != 0:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)
        return self.returncode  # type: ignore[return-value]

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def spawn(child: Child, run_dir: Path, s: Any, method: str, restart: dict | None = None, gate: Gate | None = None) -> None:
    """Start a node process in its own process group, logging to its file.

    ``fork`` (default): fork the launcher, which has every module imported and the scenario
    validated, *before* it opens any Zenoh session (a fork after ``zenoh.open`` hangs);
    the child then builds its node and connects. ``exec``: a fresh interpreter
    (``python -m fleet.runtime.host``) that imports and validates everything itself, ~2 s of
    CPU per process on this machine. ``restart`` (a process started in the middle of the run,
    :func:`fleet.runtime.host.host_main`): always ``exec``, since the launcher's Zenoh session is open.
    ``gate``: a forked child connects only once it is open (:class:`Gate`).
    """
    if method == "exec" or restart is not None:
        cmd = [
            sys.executable,
            "-m",
            "fleet.runtime.host",
            "--run-dir",
            str(run_dir),
            "--kind",
            child.kind,
            "--index",
            str(child.index),
            "--parent-pid",
            str(os.getpid()),
        ] + (["--restart", json.dumps(restart)] if restart is not None else [])
        with open(child.log_path, "ab") as logf:
            child.popen = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT, process_group=0, close_fds=True
            )
        return
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        host.run_forked(run_dir, child.kind, child.index, parent, child.log_path, s, gate)
    child.popen = Forked(pid)  # type: ignore[assignment]


def kill_now(children: list[Child]) -> None:
    """SIGKILL every child still running (a second Ctrl-C)."""
    for c in children:
        if c.popen is not None and c.popen.poll() is None:
            c.popen.kill()


def _stat(pid: int | str) -> list[str]:
    """The fields of ``/proc/<pid>/stat`` after the command name (field 3 on is index 0 on)."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def cpu_s(pid: int) -> float:
    """CPU seconds process ``pid`` has used (NaN where /proc does not say)."""
    try:
        fields = _stat(pid)
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def stop_children(children: list[Child], timeout_s: float | None = None, quiet: bool = False) -> None:
    """Wait for the children to exit (each ``timeout_s``, default its own
    ``exit_timeout_s``, extended while it keeps working: a child that used CPU during its
    last ``exit_timeout_s`` gets another, up to :data:`WORKING_WAIT_FACTOR` of them; the
    recorder, say, still writing what it has not caught up with), then SIGTERM, then
    SIGKILL; reap every one."""

    def wait_all(deadline_of: Any, among: list[Child] = children) -> None:
        for c in among:
            if c.popen is None or c.popen.returncode is not None:
                continue
            try:
                c.popen.wait(timeout=max(0.0, deadline_of(c) - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass

    t0 = time.monotonic()
    if timeout_s is not None:
        wait_all(lambda c: t0 + timeout_s)
    else:
        among = children
        for _ in range(WORKING_WAIT_FACTOR):
            used = {id(c): cpu_s(c.popen.pid) for c in among if c.popen is not None and c.popen.poll() is None}
            wait_all(lambda c, start=time.monotonic(): start + c.exit_timeout_s, among)
            among = [
                c
                for c in among
                if c.popen is not None
                and c.popen.poll() is None
                and cpu_s(c.popen.pid) > used.get(id(c), math.inf) + WORKING_CPU_S
            ]
            if not among:
                break
            if not quiet:
                log.warning(
                    "%s still working; waiting up to %.0f s more", ", ".join(c.name for c in among), among[0].exit_timeout_s
                )
    for sig, grace in ((signal.SIGTERM, TERM_GRACE_S), (signal.SIGKILL, KILL_GRACE_S)):
        alive = [c for c in children if c.popen is not None and c.popen.poll() is None]
        if not alive:
            break
        for c in alive:
            if not quiet:
                log.warning("%s did not exit; sending %s", c.name, sig.name)
            try:
                c.popen.send_signal(sig)  # type: ignore[union-attr]
            except ProcessLookupError:
                pass
        t1 = time.monotonic()
        wait_all(lambda c, until=t1 + grace: until)
    for c in children:
        if c.popen is not None:
            c.exit_code = c.popen.poll()


def zenoh_threads() -> bool:
    """True if Zenoh's runtime threads run in this process (an open session)."""
    try:
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/comm") as f:
                if f.read().strip().split("-")[0] in ("net", "app", "rx", "tx", "acc"):
                    return True
    except OSError:
        pass
    return False


def process_age_s() -> float:
    """Seconds since this process started (0 where /proc does not say)."""
    try:
        start_ticks = int(_stat("self")[19])
        with open("/proc/uptime") as f:
            uptime_s = float(f.read().split()[0])
        return max(0.0, uptime_s - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def spawn_method() -> str:
    """How to start node processes: ``FLEET_SPAWN`` (``fork``, the default, or ``exec``);
    ``exec`` when a Zenoh session is open in this process, since a fork would hang. With
    ``fork``, every plug-in is imported first so that children start at once."""
    method = os.environ.get("FLEET_SPAWN", "fork")
    if method not in SPAWN_METHODS:
        raise RunError(f"FLEET_SPAWN must be 'fork' or 'exec', got '{method}'")
    if method == "fork" and zenoh_threads():
        say("warning: a Zenoh session is open in this process; starting the nodes with exec")
        method = "exec"
    if method == "fork":
        plugins.load()
    return method


SAME_SIGNAL_S = 0.5  # a second signal this soon after the first is the same request, delivered twice


class Signals:
    """SIGINT/SIGTERM while a run goes on: the first asks it to stop (``interrupted``), the
    second SIGKILLs the children at once (``kill_now``); restored on exit, unless ``linger``
    (a command line that exits right after its run): then a signal after the run, when there
    is nothing left to stop, is ignored rather than killing the process as it exits.

    A signal within :data:`SAME_SIGNAL_S` of the first is not a second one: a supervisor such
    as ``timeout(1)`` sends its signal to the launcher and again to its process group, and
    both arrive at once (a person's second Ctrl-C comes later)."""

    def __init__(self, children: Callable[[], list[Child]]):
        self.children = children
        self.count = 0
        self.linger = False
        self.first_s = -math.inf  # time.monotonic() of the first signal

    @property
    def interrupted(self) -> bool:
        return self.count > 0

    def _on_signal(self, signum: int, frame: Any) -> None:
        now = time.monotonic()
        if now - self.first_s < SAME_SIGNAL_S:  # the first one again (never before a first: -inf)
            return
        if not self.count:
            self.first_s = now
        self.count += 1
        if self.count >= 2:  # impatient: kill the children now, still summarise
            kill_now(self.children())

    @contextmanager
    def installed(self) -> Iterator["Signals"]:
        old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, h in old.items():
                signal.signal(sig, signal.SIG_IGN if self.linger else h)


def quiet_logging() -> None:
    """WARNING and above to stderr, unless the caller set logging up already."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """Inside: SIGTERM raises ``SystemExit(143)`` (as SIGINT raises ``KeyboardInterrupt``), so
    that ``finally`` blocks run (a command stops the processes it started) either way."""

    def _raise(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    try:
        old = signal.signal(signal.SIGTERM, _raise)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
