"""The benchmarks layer: ``fleet bench`` (:mod:`fleet.cli.bench`, the thin argparse shell
over it). It sits beside the CLI, may use every layer below (scenarios, the in-process and
multi-process runtimes, the analysis and the recorder), and nothing in those layers imports
it. One module per benchmark (:mod:`~fleet.bench.inproc`, :mod:`~fleet.bench.runtime` for
``fleet bench scale``, :mod:`~fleet.bench.fanout`, :mod:`~fleet.bench.recorder`,
:mod:`~fleet.bench.claims`), each with a typed ``main(...)`` that does the measurements and
returns the report as a JSON-ready dict, and a ``render(report)`` that gives the markdown
table the command prints; progress lines go to stderr.
"""

from __future__ import annotations

import math
import os
import signal
import statistics
import sys
import time
from typing import Any

REFERENCE_LOOPS = 50_000  # the reference work: a fixed loop of the dict, tuple and float
# operations a node's Python does (16-23 ms a repeat, idle, on the README's machine at one moment)
REFERENCE_REPEATS = 7


def say(text: str) -> None:
    """A progress line on stderr."""
    print(text, file=sys.stderr, flush=True)


def ratio(a: float, b: float) -> float:
    """``a / b``, NaN when ``b`` is 0 (written as null in the JSON report)."""
    return a / b if b else math.nan


def kill_all(pids: list[int]) -> None:
    """SIGKILL and reap each of ``pids``, this process's children (one already gone is skipped)."""
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except OSError:
            pass


def sizes_text(xs: list[int]) -> str:
    """``[10, 30]`` -> ``"10,30"``, as the command line takes it."""
    return ",".join(str(x) for x in xs)


def jsonable(v: Any) -> Any:
    """``v`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    return v


def spread(xs: list[float]) -> dict[str, Any]:
    """Median, min and max of repeated measurements (and the values themselves)."""
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "values": list(xs)}


def reference_ms() -> dict[str, Any]:
    """Milliseconds one core takes now for a fixed piece of Python work, repeated
    :data:`REFERENCE_REPEATS` times (:func:`spread`): the speed the machine had at that
    moment. A shared machine's speed drifts: this one's flips between two levels ~1.6x apart
    within seconds (idle, twice this work: 22-24 or 35-39 ms a repeat), and the same runs were up to 2x slower
    on one day than another; compare reports of different days through it, and trust only
    runs side by side within one."""
    times = []
    for _ in range(REFERENCE_REPEATS):
        t0 = time.perf_counter()
        held: dict[tuple[int, int], float] = {}
        for i in range(REFERENCE_LOOPS):
            k = (i & 255, i % 7)
            held[k] = held.get(k, 0.0) + math.hypot(i, 1.0)
        times.append((time.perf_counter() - t0) * 1e3)
    return spread(times)


def machine() -> dict[str, Any]:
    """The core count, the 1-, 5- and 15-minute load averages and :func:`reference_ms` now
    (every report has them: the machine is shared, so absolute numbers are taken under
    whatever load and speed it had)."""
    return {"cpus": os.cpu_count(), "load_avg": list(os.getloadavg()), "reference_ms": reference_ms()}


def footer(report: dict[str, Any]) -> str:
    """A report's last line: its machine (:func:`machine_text`; a report saved before
    ``machine`` was recorded has only its core count) and the command that made it."""
    m = report.get("machine")
    return f"{machine_text(m) if m else str(report['cpus']) + ' CPUs'}; {report['command']}"


def machine_text(m: dict[str, Any]) -> str:
    """``2 CPUs, load average 0.5 1.2 3.0, reference work 19 ms (12-20)`` (a report's footer)."""
    la = m["load_avg"]
    ref = m.get("reference_ms")  # reports saved before it was measured have none
    return f"{m['cpus']} CPUs, load average {la[0]:.1f} {la[1]:.1f} {la[2]:.1f}" + (
        f", reference work {ref['median']:.0f} ms ({ref['min']:.0f}-{ref['max']:.0f})" if ref is not None else ""
    )
