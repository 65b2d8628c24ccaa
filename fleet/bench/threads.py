"""Where a run's CPU goes, by part, without a profiler: every thread of the launcher's process
tree read from ``/proc`` (user + system time) every :data:`SAMPLE_S` while the run goes on,
then the difference across the run's steady part (after 20 % of its ticks, to 90 %).

A part is a process role and a thread kind: the launcher, robots, positioning, target and
recorder by their process names (``fleet:robot12`` is a robot); a thread is ``python`` (the
process's main thread and its other Python threads, which Zenoh's callbacks run on) or
``zenoh`` (the Rust runtime's threads: ``app-*``, ``rx-*``, ``tx-*``, ``acc-*``, ``net-*``; in
the launcher they are the router). Nothing is added to the measured processes: a sample is a
read of their ``/proc`` files, ~10 ms of CPU per 30 robots, from this process (the report gives
the sampler's own CPU beside the parts).
"""

from __future__ import annotations

import os
import re
import threading
import time
from pathlib import Path
from typing import Any

from fleet import nodes

SAMPLE_S = 2.0  # seconds between samples (one costs ~10 ms of CPU per 30 robots, taken from the run)
WINDOW = (0.2, 0.9)  # the steady part of a run: these fractions of its wall time after tick 0
ZENOH_THREAD = re.compile(r"(app|rx|tx|acc|net)-\d+$")  # the names Zenoh's runtime gives its threads
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except (OSError, ValueError):
        return []


def _role(pid: int, root: int) -> str | None:
    if pid == root:
        return "launcher"
    try:
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None
    if not comm.startswith("fleet:"):
        return None
    name = re.sub(r"\d+$", "", comm.removeprefix("fleet:"))  # the kernel keeps 15 bytes: fleet:positioni
    return next((k.name for k in nodes.kinds() if k.name.startswith(name)), name)


def sample(root: int) -> dict[tuple[int, int], tuple[str, str, float]]:
    """``(pid, tid) -> (role, kind, CPU s)`` of every thread of ``root``'s tree now (processes
    that are not the fleet's, such as a compiler, are left out)."""
    out: dict[tuple[int, int], tuple[str, str, float]] = {}
    todo = [root]
    while todo:
        pid = todo.pop()
        todo += _children(pid)
        role = _role(pid, root)
        if role is None:
            continue
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for t in tids:
            try:
                with open(f"/proc/{pid}/task/{t}/stat") as f:
                    st = f.read()
            except OSError:
                continue
            name = st[st.index("(") + 1 : st.rindex(")")]
            f = st[st.rindex(")") + 2 :].split()
            kind = "zenoh" if ZENOH_THREAD.match(name) else "python"
            out[(pid, int(t))] = (role, kind, (int(f[11]) + int(f[12])) / _TICK)
    return out


class Sampler:
    """Samples ``root``'s tree on a thread of this process until :meth:`stop`."""

    def __init__(self, root: int):
        self.root = root
        self.samples: list[tuple[float, dict[tuple[int, int], tuple[str, str, float]]]] = []
        self.cpu_s = 0.0  # this sampler's own CPU so far
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-threads", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._done.is_set():
            self.samples.append((time.monotonic(), sample(self.root)))
            self.cpu_s = time.thread_time()
            self._done.wait(SAMPLE_S)

    def stop(self) -> None:
        self._done.set()
        self._thread.join()


def parts(
    samples: list[tuple[float, dict[Any, tuple[str, str, float]]]], t_first: float, wall_s: float, rtf: float
) -> dict[str, Any]:
    """CPU s per sim s of each part over the steady window (from the samples nearest inside
    ``t_first + WINDOW * wall_s``, monotonic seconds; ``rtf`` turns their wall span into sim
    seconds); per process for robots (``robot python`` is one robot's). Empty if the run was
    too short for two samples inside the window."""
    lo, hi = t_first + WINDOW[0] * wall_s, t_first + WINDOW[1] * wall_s
    inside = [s for s in samples if lo <= s[0] <= hi]
    if len(inside) < 2 or not rtf > 0:
        return {}
    (t0, a), (t1, b) = inside[0], inside[-1]
    sim_s = (t1 - t0) * rtf
    cpu: dict[str, float] = {}
    procs: dict[str, set[int]] = {}
    for key, (role, kind, c) in b.items():
        if key in a:  # a thread alive across the window
            cpu[f"{role} {kind}"] = cpu.get(f"{role} {kind}", 0.0) + c - a[key][2]
            procs.setdefault(role, set()).add(key[0])
    out: dict[str, Any] = {"window_sim_s": sim_s}
    for part, c in sorted(cpu.items()):
        role = part.split(" ")[0]
        per = len(procs[role]) if role == "robot" else 1
        out[part] = c / sim_s / per
    out["total"] = sum(cpu.values()) / sim_s
    return out
